"""Recorded drones replayed at wall-clock pace: the control center's load without a renderer beside it.

Why: with the simulator rendering on the same cores, a real-time run measures the renderer as much as the
center. A recording captures once (in lock-step, however slowly) every :class:`CameraFrame` and
:class:`Telemetry` the drones sent; :class:`ReplayDrone` then plays those streams back to a center at the
wall clock's pace (times a speed factor), so the only work left in the process is the center's.

The replay is **open loop**: set-points, gimbal and land commands are accepted, checked and logged, but they
do not change what is replayed — the motion is what was recorded. A center fed a recording of its own
mission computes nearly what it computed while recording, which is the point: its load, not its control.

A recording is a folder::

    manifest.json            format, version, frame rate, camera, per-drone counts; written last
    mission.json             the mission the center flew (what a center needs to fly it again)
    <drone_id>/frames.jsonl  one line per frame: seq, t_s, gimbal pitch, chunk, index in the chunk
    <drone_id>/frames_NNNNN.npz   ``images`` (n, H, W, 3) uint8, compressed, ``chunk_frames`` per file
    <drone_id>/telemetry.jsonl    one line per telemetry sample

It holds only what the drones sent and the plan: no ground truth.
"""

from __future__ import annotations

import asyncio
import json
import logging
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from swarmscan.drones.interface import Drone, DroneCapabilities
from swarmscan.drones.messages import CameraFrame, Telemetry
from swarmscan.errors import ConfigError, DroneError, InputDataError
from swarmscan.geometry.camera import CameraIntrinsics

log = logging.getLogger(__name__)

FORMAT = "swarmscan-drone-recording"
"""The manifest's ``format``: tells a recording from any other folder with a manifest."""
VERSION = 1
"""Version of the recording layout; a reader refuses others."""
LATE_POLICIES = ("queue", "latest")


@dataclass(frozen=True)
class RecordingConfig:
    """How a recording is written."""

    chunk_frames: int = 50
    """Frames per compressed ``.npz`` file: big enough for zlib to pay off and few files, small enough that a
    lazy reader decodes only a few seconds ahead."""

    def __post_init__(self) -> None:
        if self.chunk_frames < 1:
            raise ConfigError(f"chunk_frames {self.chunk_frames} must be at least 1")


@dataclass(frozen=True)
class ReplayConfig:
    """How a recording is played back."""

    speed_factor: float = 1.0
    """Recorded seconds per wall second: 1 is real time, 2 plays twice as fast (to find a center's limit)."""
    late_policy: str = "queue"
    """What a center that asks late gets: ``queue`` — every frame, in order, late (a backlog builds up if
    the center cannot keep up; nothing is lost); ``latest`` — the newest frame that is due, the older ones
    skipped (what a live video link does)."""
    preload: bool = True
    """Decode every frame into memory when the drones are opened, before the clock starts, so that decoding
    does not compete with the center for the CPU (about 0.9 MB per 640x480 frame); otherwise chunks are
    decoded on demand in a worker thread."""
    stagger: bool = False
    """Spread the drones' streams evenly over one frame period (drone k of n delayed by k/n of it). The
    lock-step simulator's cameras are synchronised, so without it every drone's frame arrives at the same
    instant — the worst case for latency; real drones' cameras are not synchronised."""

    def __post_init__(self) -> None:
        if not (self.speed_factor > 0 and np.isfinite(self.speed_factor)):
            raise ConfigError(f"speed_factor {self.speed_factor} must be a positive number")
        if self.late_policy not in LATE_POLICIES:
            raise ConfigError(f"late_policy {self.late_policy!r} must be one of {', '.join(LATE_POLICIES)}")


# --------------------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------------------
class StreamWriter:
    """Appends one drone's frames and telemetry to its folder."""

    def __init__(self, folder: Path, drone_id: str, config: RecordingConfig):
        self.folder = folder
        self.drone_id = drone_id
        self.config = config
        folder.mkdir(parents=True, exist_ok=True)
        self._frames_fh = open(folder / "frames.jsonl", "w", encoding="utf-8")  # noqa: SIM115
        self._tel_fh = open(folder / "telemetry.jsonl", "w", encoding="utf-8")  # noqa: SIM115
        self._buffer: list[np.ndarray] = []
        self._chunk = 0
        self.n_frames = 0
        self.n_telemetry = 0
        self.first_t_s: float | None = None
        self.last_t_s: float | None = None
        self.intrinsics: CameraIntrinsics | None = None

    def add_frame(self, frame: CameraFrame) -> None:
        if self.intrinsics is None:
            self.intrinsics = frame.intrinsics
        elif frame.intrinsics != self.intrinsics:
            raise DroneError(f"drone {self.drone_id}: the camera intrinsics changed mid-stream; a recording "
                             "holds one camera per drone")
        self._frames_fh.write(json.dumps({"seq": int(frame.seq), "t_s": float(frame.t_s),
                                          "gimbal_pitch_rad": float(frame.gimbal_pitch_rad),
                                          "chunk": self._chunk, "index": len(self._buffer)}) + "\n")
        self._buffer.append(np.ascontiguousarray(frame.image_rgb, dtype=np.uint8))
        self.n_frames += 1
        self.first_t_s = float(frame.t_s) if self.first_t_s is None else self.first_t_s
        self.last_t_s = float(frame.t_s)
        if len(self._buffer) >= self.config.chunk_frames:
            self._flush_chunk()

    def add_telemetry(self, samples: list[Telemetry]) -> None:
        for s in samples:
            self._tel_fh.write(json.dumps({"t_s": float(s.t_s),
                                           "attitude_rpy_rad": [float(v) for v in s.attitude_rpy_rad],
                                           "height_m": float(s.height_m),
                                           "velocity_flu_mps": [float(v) for v in s.velocity_flu_mps],
                                           "battery_frac": float(s.battery_frac),
                                           "range_down_m": float(s.range_down_m)}) + "\n")
            self.n_telemetry += 1

    def _flush_chunk(self) -> None:
        if not self._buffer:
            return
        np.savez_compressed(self.folder / f"frames_{self._chunk:05d}.npz", images=np.stack(self._buffer))
        self._buffer = []
        self._chunk += 1

    def close(self) -> dict:
        """Write what is buffered; the drone's entry of the manifest."""
        self._flush_chunk()
        self._frames_fh.close()
        self._tel_fh.close()
        return {"frames": self.n_frames, "telemetry": self.n_telemetry, "chunks": self._chunk,
                "first_t_s": self.first_t_s, "last_t_s": self.last_t_s,
                "intrinsics": self.intrinsics.to_dict() if self.intrinsics else None}


class RecordingDrone(Drone):
    """Wraps any :class:`Drone` and writes down every frame and telemetry sample it hands the center.

    A wrapper rather than a hook in the simulator: whatever sits behind the interface (simulator, a real
    link) can be recorded, and only what crossed the interface — what a center can know — is kept.
    """

    def __init__(self, inner: Drone, writer: StreamWriter):
        self.inner = inner
        self.drone_id = inner.drone_id
        self.capabilities = inner.capabilities
        self._writer = writer
        self.commands = 0

    async def connect(self) -> None:
        await self.inner.connect()

    async def takeoff(self) -> None:
        await self.inner.takeoff()

    async def send_velocity_flu(self, v_flu_mps: np.ndarray, yaw_rate_radps: float) -> None:
        self.commands += 1
        await self.inner.send_velocity_flu(v_flu_mps, yaw_rate_radps)

    async def set_gimbal_pitch(self, pitch_rad: float) -> None:
        await self.inner.set_gimbal_pitch(pitch_rad)

    async def next_frame(self) -> CameraFrame | None:
        frame = await self.inner.next_frame()
        if frame is not None:
            self._writer.add_frame(frame)
        return frame

    def drain_telemetry(self) -> list[Telemetry]:
        samples = self.inner.drain_telemetry()
        self._writer.add_telemetry(samples)
        return samples

    async def land(self) -> None:
        await self.inner.land()

    async def close(self) -> None:
        await self.inner.close()


# --------------------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _FrameMeta:
    seq: int
    t_s: float
    gimbal_pitch_rad: float
    chunk: int
    index: int


def _bad(root: Path, what: str) -> InputDataError:
    return InputDataError(f"drone recording {root}: {what}; record it again with "
                          "swarmscan.drones.replay_adapter.record() or point at a complete recording")


class Recording:
    """A recording folder, checked on opening; see the module docstring for the layout."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        mf = self.root / "manifest.json"
        if not self.root.is_dir():
            raise _bad(self.root, "folder does not exist")
        if not mf.is_file():
            raise _bad(self.root, "manifest.json is missing (not a recording, or the recording was interrupted)")
        try:
            self.manifest = json.loads(mf.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise _bad(self.root, f"manifest.json is unreadable ({exc})") from None
        if not isinstance(self.manifest, dict) or self.manifest.get("format") != FORMAT:
            raise _bad(self.root, "manifest.json is not a drone recording's manifest")
        if self.manifest.get("version") != VERSION:
            raise _bad(self.root, f"recording version {self.manifest.get('version')!r} is not supported "
                                  f"(this reader knows version {VERSION})")
        drones = self.manifest.get("drones")
        if not isinstance(drones, dict) or not drones:
            raise _bad(self.root, "manifest.json lists no drones")
        self.drone_ids: list[str] = sorted(drones)
        self.frame_rate_hz = float(self.manifest.get("frame_rate_hz", 0.0))
        self._frames: dict[str, list[_FrameMeta]] = {}
        self._telemetry: dict[str, list[Telemetry]] = {}
        self._intrinsics: dict[str, CameraIntrinsics] = {}
        self._chunk_sizes: dict[str, list[int]] = {}
        for d in self.drone_ids:
            self._load_meta(d, drones[d])

    def _load_meta(self, d: str, entry: dict) -> None:
        folder = self.root / d
        try:
            frames = [_FrameMeta(int(r["seq"]), float(r["t_s"]), float(r["gimbal_pitch_rad"]), int(r["chunk"]),
                                 int(r["index"])) for r in _read_jsonl(folder / "frames.jsonl")]
            tel = [Telemetry(d, float(r["t_s"]), np.asarray(r["attitude_rpy_rad"], float), float(r["height_m"]),
                             np.asarray(r["velocity_flu_mps"], float), float(r["battery_frac"]),
                             float(r.get("range_down_m", "nan")))
                   for r in _read_jsonl(folder / "telemetry.jsonl")]
            self._intrinsics[d] = CameraIntrinsics.from_dict(entry["intrinsics"]) if frames else None
        except FileNotFoundError as exc:
            raise _bad(self.root, f"drone {d}: {Path(exc.filename).name} is missing") from None
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise _bad(self.root, f"drone {d}: stream index is corrupt ({type(exc).__name__}: {exc})") from None
        if len(frames) != entry.get("frames") or len(tel) != entry.get("telemetry"):
            raise _bad(self.root, f"drone {d}: {len(frames)} frames / {len(tel)} telemetry samples on disk, the "
                                  f"manifest says {entry.get('frames')} / {entry.get('telemetry')} (truncated?)")
        if any(b.t_s < a.t_s for a, b in zip(frames, frames[1:], strict=False)):
            raise _bad(self.root, f"drone {d}: frame times go backwards")
        chunks = sorted({f.chunk for f in frames})
        if chunks != list(range(int(entry.get("chunks", -1)))):
            raise _bad(self.root, f"drone {d}: the frame index names chunks {chunks[:3]}..., the manifest "
                                  f"{entry.get('chunks')} chunk(s)")
        for c in chunks:
            if not (folder / f"frames_{c:05d}.npz").is_file():
                raise _bad(self.root, f"drone {d}: frames_{c:05d}.npz is missing")
        self._chunk_sizes[d] = [1 + max(f.index for f in frames if f.chunk == c) for c in chunks]
        self._frames[d] = frames
        self._telemetry[d] = tel

    def frames(self, drone_id: str) -> list[_FrameMeta]:
        return self._frames[self._known(drone_id)]

    def telemetry(self, drone_id: str) -> list[Telemetry]:
        return self._telemetry[self._known(drone_id)]

    def intrinsics(self, drone_id: str) -> CameraIntrinsics | None:
        return self._intrinsics[self._known(drone_id)]

    def load_chunk(self, drone_id: str, chunk: int) -> np.ndarray:
        """(n, H, W, 3) uint8 images of one chunk; InputDataError if the file is corrupt."""
        path = self.root / self._known(drone_id) / f"frames_{chunk:05d}.npz"
        try:
            with np.load(path) as z:
                images = z["images"]
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
            raise _bad(self.root, f"drone {drone_id}: {path.name} is corrupt ({type(exc).__name__})") from None
        if images.dtype != np.uint8 or images.ndim != 4 or images.shape[-1] != 3:
            raise _bad(self.root, f"drone {drone_id}: {path.name} holds {images.dtype} {images.shape}, "
                                  "not (n, H, W, 3) uint8 images")
        if len(images) < self._chunk_sizes[drone_id][chunk]:
            raise _bad(self.root, f"drone {drone_id}: {path.name} holds {len(images)} images, the index "
                                  f"{self._chunk_sizes[drone_id][chunk]}")
        return images

    def n_chunks(self, drone_id: str) -> int:
        return len(self._chunk_sizes[self._known(drone_id)])

    def mission(self):
        """The mission the recorded center flew (:class:`swarmscan.planning.mission.Mission`)."""
        from swarmscan.planning.mission import load_mission

        return load_mission(self.root / str(self.manifest.get("mission", "mission.json")))

    def _known(self, drone_id: str) -> str:
        if drone_id not in self._frames:
            raise ConfigError(f"drone {drone_id!r} is not in recording {self.root} (it has "
                              f"{', '.join(self.drone_ids)})")
        return drone_id


def _read_jsonl(path: Path) -> list[dict]:
    with open(path, encoding="utf-8") as fh:
        return [json.loads(line) for line in fh if line.strip()]


class ReplayClock:
    """Maps recorded mission time to the wall clock; one shared by the drones of a replay keeps them in step.

    Starts at the first take-off (or first frame request): recorded time ``t0_s`` is then "now".
    """

    def __init__(self, t0_s: float, speed_factor: float = 1.0):
        self.t0_s = float(t0_s)
        self.speed_factor = float(speed_factor)
        self.wall0: float | None = None

    @property
    def started(self) -> bool:
        return self.wall0 is not None

    def start(self) -> None:
        if self.wall0 is None:
            self.wall0 = time.perf_counter()

    def due_wall(self, t_s: float) -> float:
        """``time.perf_counter()`` value at which recorded time ``t_s`` comes due."""
        assert self.wall0 is not None
        return self.wall0 + (t_s - self.t0_s) / self.speed_factor

    def now_t_s(self) -> float:
        """Recorded time now (``t0_s`` before the start)."""
        if self.wall0 is None:
            return self.t0_s
        return self.t0_s + (time.perf_counter() - self.wall0) * self.speed_factor


@dataclass(frozen=True)
class FrameTiming:
    """When one replayed frame came due and when the center got it (``time.perf_counter()`` seconds)."""

    seq: int
    """The frame's sequence number."""
    t_s: float
    """Its recorded mission time, seconds."""
    due_wall_s: float
    """When it arrived (came due): the drone sent it then."""
    delivered_wall_s: float
    """When ``next_frame()`` handed it to the center."""
    backlog: int
    """Frames already due but not yet handed out at that moment (queue policy), skipped ones excluded."""


@dataclass
class ReplayStats:
    """What one replayed drone delivered; the latency figures of a bench start here."""

    frames_recorded: int = 0
    """Frames in the recording."""
    frames_delivered: int = 0
    """Frames handed to the center."""
    frames_skipped: int = 0
    """Frames passed over because newer ones were due (``latest`` policy)."""
    frames_due_undelivered: int = 0
    """Frames that had come due but were never handed out when the stream ended (land/close): the backlog left."""
    max_backlog: int = 0
    """Largest number of due, waiting frames seen when a frame was handed out."""
    commands: int = 0
    """Velocity and gimbal commands accepted (and ignored: the replay is open loop)."""
    timings: list[FrameTiming] = field(default_factory=list)
    """One per delivered frame, in order."""


class ReplayDrone(Drone):
    """One recorded drone behind the :class:`Drone` interface; open loop (see the module docstring).

    Create them with :func:`open_replay` so that all drones of a recording share one clock.
    """

    def __init__(self, recording: Recording, drone_id: str, clock: ReplayClock, config: ReplayConfig | None = None,
                 images: list[np.ndarray] | None = None, offset_s: float = 0.0):
        """``offset_s``: delay of this drone's streams (frames and telemetry) in recorded seconds."""
        self.recording = recording
        self.drone_id = drone_id
        self.config = config or ReplayConfig()
        self.capabilities = DroneCapabilities(gimbal_pitch=True, position_setpoints=False,
                                              max_speed_mps=float(recording.manifest.get("max_speed_mps", 8.0)))
        self._clock = clock
        self._offset_s = float(offset_s)
        self._frames = recording.frames(drone_id)
        self._telemetry = recording.telemetry(drone_id)
        self._intrinsics = recording.intrinsics(drone_id)
        self._images = images  # preloaded chunks, or None: decode on demand
        self._cached: tuple[int, np.ndarray] | None = None
        self._next = 0
        self._tel_next = 0
        self._connected = False
        self._ended = False
        self._closed = False
        self._waiting = False
        self.stats = ReplayStats(frames_recorded=len(self._frames))

    async def connect(self) -> None:
        if self._closed:
            raise DroneError(f"drone {self.drone_id}: link closed")
        self._connected = True
        log.debug("replay drone %s: connected (%d frames recorded)", self.drone_id, len(self._frames))

    def _check(self) -> None:
        if self._closed:
            raise DroneError(f"drone {self.drone_id}: link closed")
        if not self._connected:
            raise DroneError(f"drone {self.drone_id}: not connected (call connect() first)")

    async def takeoff(self) -> None:
        """The recording starts airborne (after the recorded take-off): starts the replay clock."""
        self._check()
        self._clock.start()

    async def send_velocity_flu(self, v_flu_mps: np.ndarray, yaw_rate_radps: float) -> None:
        self._check()
        v = np.asarray(v_flu_mps, dtype=float).reshape(-1)
        if v.shape != (3,) or not np.all(np.isfinite(v)) or not np.isfinite(yaw_rate_radps):
            raise DroneError(f"drone {self.drone_id}: bad velocity command {v_flu_mps!r}, {yaw_rate_radps!r}")
        self.stats.commands += 1
        log.debug("replay drone %s: velocity %s, yaw rate %.3f (ignored: open loop)", self.drone_id, v,
                  yaw_rate_radps)

    async def set_gimbal_pitch(self, pitch_rad: float) -> None:
        self._check()
        if not np.isfinite(pitch_rad):
            raise DroneError(f"drone {self.drone_id}: bad gimbal pitch {pitch_rad!r}")
        self.stats.commands += 1
        log.debug("replay drone %s: gimbal %.3f rad (ignored: open loop)", self.drone_id, pitch_rad)

    async def next_frame(self) -> CameraFrame | None:
        if self._closed or self._ended:
            return None
        self._check()
        if self._waiting:
            raise DroneError(f"drone {self.drone_id}: next_frame() is already being awaited")
        self._clock.start()
        if self._next >= len(self._frames):
            self._end()
            return None
        self._waiting = True
        try:
            i = self._next
            if self.config.late_policy == "latest":
                newest = self._newest_due()
                if newest > i:
                    self.stats.frames_skipped += newest - i
                    i = newest
            meta = self._frames[i]
            delay = self._clock.due_wall(meta.t_s + self._offset_s) - time.perf_counter()
            if delay > 0:
                await asyncio.sleep(delay)
            image = await self._image(meta)
        finally:
            self._waiting = False
        if self._ended or self._closed:  # landed while we waited
            return None
        now = time.perf_counter()
        self._next = i + 1
        backlog = max(0, self._newest_due() - i)
        self.stats.frames_delivered += 1
        self.stats.max_backlog = max(self.stats.max_backlog, backlog)
        due = self._clock.due_wall(meta.t_s + self._offset_s)
        self.stats.timings.append(FrameTiming(meta.seq, meta.t_s, due, now, backlog))
        return CameraFrame(self.drone_id, meta.seq, meta.t_s, image, self._intrinsics, meta.gimbal_pitch_rad)

    def _newest_due(self) -> int:
        """Index of the newest frame due now (-1 if none)."""
        t_now = self._clock.now_t_s() - self._offset_s
        lo, hi = self._next, len(self._frames)  # frames are in time order: bisect from the next one
        while lo < hi:
            mid = (lo + hi) // 2
            if self._frames[mid].t_s <= t_now:
                lo = mid + 1
            else:
                hi = mid
        return lo - 1

    async def _image(self, meta: _FrameMeta) -> np.ndarray:
        if self._images is not None:
            return self._images[meta.chunk][meta.index]
        if self._cached is None or self._cached[0] != meta.chunk:
            self._cached = (meta.chunk, await asyncio.to_thread(self.recording.load_chunk, self.drone_id, meta.chunk))
        return self._cached[1][meta.index]

    def drain_telemetry(self) -> list[Telemetry]:
        if not self._clock.started or self._closed:
            return []
        t_now = self._clock.now_t_s() - self._offset_s
        start = self._tel_next
        n = len(self._telemetry)
        while self._tel_next < n and self._telemetry[self._tel_next].t_s <= t_now:
            self._tel_next += 1
        return self._telemetry[start:self._tel_next]

    def _end(self) -> None:
        if self._ended:
            return
        self._ended = True
        if self._clock.started:
            self.stats.frames_due_undelivered = max(0, self._newest_due() - self._next + 1)

    async def land(self) -> None:
        """Accepted and logged; ends the frame stream (the recording does not descend)."""
        if not self._ended:
            log.info("replay drone %s: land at recorded t=%.1f s; %d/%d frames delivered", self.drone_id,
                     self._clock.now_t_s(), self.stats.frames_delivered, len(self._frames))
        self._end()

    async def close(self) -> None:
        self._end()
        self._closed = True


def open_replay(root: str | Path, config: ReplayConfig | None = None,
                drone_ids: list[str] | None = None) -> dict[str, ReplayDrone]:
    """The drones of a recording (all, or ``drone_ids``) on one shared clock, ready for a center.

    With ``config.preload`` every frame is decoded here, before the clock starts.
    """
    cfg = config or ReplayConfig()
    rec = root if isinstance(root, Recording) else Recording(root)
    ids = list(drone_ids) if drone_ids is not None else rec.drone_ids
    for d in ids:
        rec.frames(d)  # ConfigError for an unknown id
    firsts = [rec.frames(d)[0].t_s for d in ids if rec.frames(d)]
    clock = ReplayClock(min(firsts) if firsts else 0.0, cfg.speed_factor)
    period_s = 1.0 / rec.frame_rate_hz if rec.frame_rate_hz > 0 else 0.0
    drones = {}
    for k, d in enumerate(ids):
        images = None
        if cfg.preload:
            images = [rec.load_chunk(d, c) for c in range(rec.n_chunks(d))]
        offset = period_s * k / len(ids) if cfg.stagger else 0.0
        drones[d] = ReplayDrone(rec, d, clock, cfg, images, offset)
    return drones
