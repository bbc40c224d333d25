import multiprocessing as mp
import os
import signal
import time

import numpy as np
import pytest

from swarmscan.center.store import FrameStore
from swarmscan.errors import StoreError
from swarmscan.geometry import CameraIntrinsics, Pose

CAM = CameraIntrinsics.from_fov(64, 48, np.radians(90))


def _writer(db_path, n):
    store = FrameStore(db_path)
    rng = np.random.default_rng(0)
    for i in range(n):
        img = rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)
        store.add("d0", i, i * 0.1, img, Pose.from_yaw_pitch(np.array([i, 0.0, 1.0]), 1.5, 0.0), CAM)


def test_round_trip(tmp_path):
    with FrameStore(tmp_path / "frames.sqlite") as store:
        T = Pose.from_yaw_pitch(np.array([1.0, -4.0, 2.0]), np.pi / 2, -0.1)
        path = store.add("d1", 3, 0.3, np.zeros((48, 64, 3), np.uint8), T, CAM, pos_std_m=0.05, segment="front")
        assert path.exists()
    with FrameStore(tmp_path / "frames.sqlite", readonly=True) as store:
        (f,) = list(store.frames())
        assert (f.drone_id, f.seq, f.segment) == ("d1", 3, "front")
        np.testing.assert_allclose(f.T_world_cam.matrix, T.matrix, atol=1e-9)
        assert f.intrinsics == CAM


def test_missing_store_is_a_clear_error(tmp_path):
    with pytest.raises(StoreError, match="simulate"):
        FrameStore(tmp_path / "nope.sqlite", readonly=True)


def test_killed_writer_loses_no_committed_frame(tmp_path):
    db = tmp_path / "frames.sqlite"
    proc = mp.get_context("spawn").Process(target=_writer, args=(db, 100000))
    proc.start()
    deadline = time.time() + 60
    while time.time() < deadline and (not db.exists() or os.path.getsize(db) < 1):
        time.sleep(0.05)
    time.sleep(1.5)
    os.kill(proc.pid, signal.SIGKILL)
    proc.join()
    with FrameStore(db, readonly=True) as store:
        frames = list(store.frames())
    assert len(frames) > 5
    for f in frames:  # every committed row has its complete image
        data = f.image_path.read_bytes()
        assert data[:2] == b"\xff\xd8" and data[-2:] == b"\xff\xd9"
    assert [f.seq for f in frames] == list(range(len(frames)))


def test_the_digest_follows_the_content_not_the_files(tmp_path):
    db = tmp_path / "frames.sqlite"
    _writer(db, 3)
    with FrameStore(db, readonly=True) as store:
        first = store.digest()
    wal = tmp_path / "frames.sqlite-wal"
    wal.touch()  # what a reader of a WAL database may do
    with FrameStore(db, readonly=True) as store:
        assert store.digest() == first
    with FrameStore(db) as store:
        store.add("d0", 7, 0.7, np.zeros((48, 64, 3), np.uint8), Pose.identity(), CAM)
    with FrameStore(db, readonly=True) as store:
        assert store.digest() != first
