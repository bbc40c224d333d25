"""ReplayDrone plays a recording back faithfully and at the asked pace, open loop, and refuses bad recordings."""

import asyncio
import json
import time

import numpy as np
import pytest

from swarmscan.drones.interface import Drone
from swarmscan.drones.messages import CameraFrame, Telemetry
from swarmscan.drones.replay_adapter import (
    RecordingConfig,
    ReplayConfig,
    ReplayDrone,
    StreamWriter,
    open_replay,
)
from swarmscan.errors import ConfigError, DroneError, InputDataError, SwarmScanError
from swarmscan.geometry.camera import CameraIntrinsics
from swarmscan.pipeline.record import record
from swarmscan.run_folder import atomic_write_json
from swarmscan.sim.scenario import Scenario, load_scenario

K = CameraIntrinsics(32, 24, 16.0, 16.0, 15.5, 11.5)


def _synthetic(root, n_frames=12, rate_hz=10.0, t0=5.0, chunk=5, drones=("d0",)):
    """A recording written by the real writer from made-up frames: image value = seq, telemetry at 4x rate."""
    entries = {}
    for d in drones:
        w = StreamWriter(root / d, d, RecordingConfig(chunk_frames=chunk))
        for k in range(n_frames):
            t = t0 + k / rate_hz
            w.add_telemetry([Telemetry(d, t - 0.25 / rate_hz * j, np.array([0.0, 0.0, 0.1 * k]), 2.0,
                                       np.array([1.0, 0.0, 0.0]), 0.9) for j in (3, 2, 1, 0)])
            img = np.full((K.height, K.width, 3), k % 256, np.uint8)
            img[0, 0] = (hash(d) % 256, 0, 0)
            w.add_frame(CameraFrame(d, k, t, img, K, -0.1))
        entries[d] = w.close()
    atomic_write_json(root / "manifest.json", {"format": "swarmscan-drone-recording", "version": 1,
                                               "scenario": "synthetic", "frame_rate_hz": rate_hz,
                                               "duration_s": n_frames / rate_hz, "drones": entries})
    return root


async def _play(drone: Drone, between=None):
    await drone.connect()
    await drone.takeoff()
    frames, tel = [], []
    while (f := await drone.next_frame()) is not None:
        frames.append(f)
        tel.extend(drone.drain_telemetry())
        await drone.send_velocity_flu(np.array([1.0, 0.0, 0.0]), 0.1)
        await drone.set_gimbal_pitch(-0.5)
        if between:
            await between(f)
    await drone.land()
    await drone.close()
    return frames, tel


def test_replays_every_frame_and_sample_in_order_paced_by_the_speed_factor(tmp_path):
    root = _synthetic(tmp_path / "rec", n_frames=12, rate_hz=10.0)
    speed = 4.0
    drone = open_replay(root, ReplayConfig(speed_factor=speed))["d0"]
    assert isinstance(drone, ReplayDrone) and isinstance(drone, Drone)
    t0 = time.perf_counter()
    frames, tel = asyncio.run(_play(drone))
    wall = time.perf_counter() - t0
    assert [f.seq for f in frames] == list(range(12))
    assert all(int(f.image_rgb[5, 5, 0]) == f.seq for f in frames)
    assert all(f.intrinsics == K and f.gimbal_pitch_rad == -0.1 and f.drone_id == "d0" for f in frames)
    ts = [f.t_s for f in frames]
    assert np.all(np.diff(ts) > 0) and ts[0] == pytest.approx(5.0)
    t_tel = [s.t_s for s in tel]
    assert len(tel) == 48 and np.all(np.diff(t_tel) >= 0)
    # 1.1 recorded seconds at 4x: 0.275 s of wall; generous upper bound for a loaded machine
    assert 0.27 <= wall < 2.0
    st = drone.stats
    assert st.frames_delivered == 12 and st.frames_skipped == 0 and st.commands == 24
    dues = np.array([tm.due_wall_s for tm in st.timings])
    assert np.diff(dues) == pytest.approx(np.full(11, 0.1 / speed))
    assert all(tm.delivered_wall_s >= tm.due_wall_s for tm in st.timings)


def test_commands_do_not_change_what_is_replayed(tmp_path):
    root = _synthetic(tmp_path / "rec", n_frames=6)
    a, _ = asyncio.run(_play(open_replay(root, ReplayConfig(speed_factor=20.0))["d0"]))
    drone = open_replay(root, ReplayConfig(speed_factor=20.0, preload=False))["d0"]

    async def wild(_f):
        await drone.send_velocity_flu(np.array([-3.0, 2.0, 1.0]), -0.4)

    b, _ = asyncio.run(_play(drone, wild))
    assert [(f.seq, f.t_s) for f in a] == [(f.seq, f.t_s) for f in b]
    assert all(np.array_equal(x.image_rgb, y.image_rgb) for x, y in zip(a, b, strict=True))


def test_a_slow_reader_builds_a_backlog_or_skips_with_latest(tmp_path):
    root = _synthetic(tmp_path / "rec", n_frames=10, rate_hz=10.0)

    async def slow(_f):
        await asyncio.sleep(0.05)  # 2 frame periods at 4x

    q = open_replay(root, ReplayConfig(speed_factor=4.0))["d0"]
    fq, _ = asyncio.run(_play(q, slow))
    assert len(fq) == 10 and q.stats.max_backlog >= 2 and q.stats.frames_skipped == 0
    latest = open_replay(root, ReplayConfig(speed_factor=4.0, late_policy="latest"))["d0"]
    fl, _ = asyncio.run(_play(latest, slow))
    assert latest.stats.frames_skipped > 0 and len(fl) + latest.stats.frames_skipped == 10
    assert np.all(np.diff([f.seq for f in fl]) > 0)


def test_drones_share_one_clock_and_land_ends_the_stream(tmp_path):
    root = _synthetic(tmp_path / "rec", n_frames=4, drones=("d0", "d1"))
    drones = open_replay(root, ReplayConfig(speed_factor=10.0))
    assert sorted(drones) == ["d0", "d1"]
    assert open_replay(root, drone_ids=["d1"])["d1"].drone_id == "d1"
    with pytest.raises(ConfigError, match="d7"):
        open_replay(root, drone_ids=["d7"])

    async def main():
        out = await asyncio.gather(*(_play(d) for d in drones.values()))
        again = await drones["d0"].next_frame()
        return out, again

    (a, b), again = asyncio.run(main())
    assert len(a[0]) == len(b[0]) == 4 and again is None
    due = [[tm.due_wall_s for tm in d.stats.timings] for d in drones.values()]
    assert due[0] == pytest.approx(due[1])

    staggered = open_replay(root, ReplayConfig(speed_factor=10.0, stagger=True))
    asyncio.run(_gather(staggered))
    due = [np.array([tm.due_wall_s for tm in d.stats.timings]) for d in staggered.values()]
    assert due[1] - due[0] == pytest.approx(np.full(4, 0.1 / 2 / 10.0))  # half a period apart, at 10x


async def _gather(drones):
    return await asyncio.gather(*(_play(d) for d in drones.values()))


def test_misuse_raises_drone_error(tmp_path):
    drone = open_replay(_synthetic(tmp_path / "rec", n_frames=2))["d0"]

    async def main():
        with pytest.raises(DroneError, match="connect"):
            await drone.takeoff()
        await drone.connect()
        with pytest.raises(DroneError, match="bad velocity"):
            await drone.send_velocity_flu(np.array([np.nan, 0, 0]), 0.0)
        with pytest.raises(DroneError, match="gimbal"):
            await drone.set_gimbal_pitch(float("inf"))

    asyncio.run(main())


def _one_line(exc: SwarmScanError) -> str:
    msg = str(exc)
    assert "\n" not in msg and "record" in msg
    return msg


def test_missing_or_corrupt_recordings_are_one_line_input_data_errors(tmp_path):
    with pytest.raises(InputDataError, match="does not exist"):
        open_replay(tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputDataError, match="manifest.json is missing") as e:
        open_replay(tmp_path / "empty")
    _one_line(e.value)

    root = _synthetic(tmp_path / "a", n_frames=7, chunk=5)
    (root / "manifest.json").write_text("{not json")
    with pytest.raises(InputDataError, match="unreadable") as e:
        open_replay(root)
    _one_line(e.value)

    root = _synthetic(tmp_path / "b", n_frames=7, chunk=5)
    lines = (root / "d0" / "frames.jsonl").read_text().splitlines()
    (root / "d0" / "frames.jsonl").write_text("\n".join(lines[:-2]) + "\n")
    with pytest.raises(InputDataError, match="truncated") as e:
        open_replay(root)
    _one_line(e.value)

    root = _synthetic(tmp_path / "c", n_frames=7, chunk=5)
    (root / "d0" / "frames_00001.npz").write_bytes(b"PK\x03\x04 garbage")
    with pytest.raises(InputDataError, match="frames_00001.npz is corrupt") as e:
        open_replay(root)
    _one_line(e.value)
    lazy = open_replay(root, ReplayConfig(speed_factor=50.0, preload=False))["d0"]  # found when it is needed
    with pytest.raises(InputDataError, match="corrupt"):
        asyncio.run(_play(lazy))

    root = _synthetic(tmp_path / "d", n_frames=3)
    (root / "d0" / "telemetry.jsonl").unlink()
    with pytest.raises(InputDataError, match="telemetry.jsonl is missing") as e:
        open_replay(root)
    _one_line(e.value)

    root = _synthetic(tmp_path / "e", n_frames=3)
    m = json.loads((root / "manifest.json").read_text())
    m["version"] = 99
    (root / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(InputDataError, match="version 99"):
        open_replay(root)
    with pytest.raises(ConfigError):
        ReplayConfig(late_policy="newest")


@pytest.fixture(scope="module")
def small_recording(tmp_path_factory):
    """A few seconds of the ``small`` scenario flown by the real center (small images to stay fast)."""
    d = load_scenario("small").to_dict()
    d["camera"].update(width=160, height=120)
    root = tmp_path_factory.mktemp("rec") / "small"
    return record(Scenario.from_dict(d), root, 3.5, config=RecordingConfig(chunk_frames=4))


def test_record_the_simulator_and_replay_it_to_a_center(small_recording):
    drones = open_replay(small_recording, ReplayConfig(speed_factor=5.0))
    assert sorted(drones) == ["d0", "d1"]
    files = {p.name for p in small_recording.rglob("*")}
    assert not {f for f in files if "truth" in f or f.endswith(".tum")}  # no ground truth in a recording
    mission = drones["d0"].recording.mission()
    assert [p.id for p in mission.drones] == ["d0", "d1"]

    async def main():
        return await asyncio.gather(*(_play(d) for d in drones.values()))

    for (frames, tel), drone in zip(asyncio.run(main()), drones.values(), strict=True):
        meta = drone.recording.frames(drone.drone_id)
        assert len(frames) == len(meta) >= 5
        assert [f.seq for f in frames] == [m.seq for m in meta] and frames[-1].t_s >= 3.5
        assert frames[0].image_rgb.shape == (120, 160, 3) and frames[0].image_rgb.std() > 1.0
        assert [s.t_s for s in tel] == [s.t_s for s in drone.recording.telemetry(drone.drone_id)]
