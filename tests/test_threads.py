import threading

from fabricate.threads import two_at_a_time


def test_two_at_a_time_gives_each_result_in_order_on_two_threads():
    names = []

    def work(i):
        names.append(threading.current_thread().name)
        return i * i

    assert two_at_a_time(work, list(range(7))) == [i * i for i in range(7)]
    assert all(n != threading.main_thread().name for n in names)  # on the pool's threads
    names.clear()
    assert two_at_a_time(work, [3]) == [9] and names == [threading.main_thread().name]
    assert two_at_a_time(work, []) == []
