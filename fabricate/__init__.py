"""fabricate: 3D L-systems to closed, manifold, printer-ready solids."""

__version__ = "0.1.0"
