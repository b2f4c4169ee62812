"""Two Python threads sharing one map: inserts and queries are serialised, never corrupt."""

import threading


from conftest import room_cloud
from octofuse import OccupancyMap


def test_concurrent_inserts_equal_sequential_ones():
    # disjoint rooms far apart, so the result cannot depend on the order of the scans
    clouds = [(room_cloud(4000, seed=i) + [20.0 * i, 0, 0], (20.0 * i, 0, 1)) for i in range(4)]
    shared = OccupancyMap(0.1)
    errors = []

    def work(items):
        try:
            for points, origin in items:
                shared.insert_point_cloud(points, origin)
                shared.occupancy(points[:100])
                shared.to_bytes("bt")
        except Exception as e:  # pragma: no cover - reported below
            errors.append(e)

    threads = [threading.Thread(target=work, args=(clouds[i::2],)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    sequential = OccupancyMap(0.1)
    for points, origin in clouds:
        sequential.insert_point_cloud(points, origin)
    assert shared.to_bytes("ot") == sequential.to_bytes("ot")


def test_thread_count_does_not_change_the_tree():
    points = room_cloud(10000, seed=4)
    trees = []
    for threads in (1, 2, 3):
        m = OccupancyMap(0.1, threads=threads)
        m.insert_point_cloud(points, (0, 0, 1), discretize=False)
        trees.append(m.to_bytes("ot"))
    assert trees[0] == trees[1] == trees[2]


def test_long_inserts_release_the_gil():
    points = room_cloud(200000, seed=5)
    m = OccupancyMap(0.05, threads=1)
    count, done = [0], threading.Event()

    def spin():
        while not done.is_set():
            count[0] += 1

    t = threading.Thread(target=spin)
    t.start()
    try:
        before = count[0]
        m.insert_point_cloud(points, (0, 0, 1))  # ~0.5 s of C++ work
        during = count[0] - before
    finally:
        done.set()
        t.join()
    # with the GIL held the other thread would not run at all during the call
    assert during > 10000


def test_concurrent_inserts_into_two_maps_equal_sequential_ones():
    # two maps, each inserted into from its own Python thread, their parallel parts run by the
    # one process-wide pool: a worker runs parts of both maps' inserts in turn, and neither
    # map's trace may see marks the other's left in a worker
    origins = [[(0.15 * (i % 12) - 0.8, 0.3 * k - 0.2, 1.0) for i in range(24)] for k in range(2)]
    clouds = [[(room_cloud(20000, seed=10 * k + i, origin=o), o) for i, o in enumerate(row)]
              for k, row in enumerate(origins)]
    maps = [OccupancyMap(0.1, threads=3) for _ in range(2)]
    errors = []

    def work(m, items):
        try:
            for points, origin in items:
                m.insert_point_cloud(points, origin)
        except Exception as e:  # pragma: no cover - reported below
            errors.append(e)

    threads = [threading.Thread(target=work, args=(maps[k], clouds[k])) for k in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    for k in range(2):
        alone = OccupancyMap(0.1, threads=3)
        for points, origin in clouds[k]:
            alone.insert_point_cloud(points, origin)
        assert maps[k].to_bytes("ot") == alone.to_bytes("ot")
