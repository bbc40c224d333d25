"""The control center under stress: killed mid-flight, and rough bounds larger than the building."""

import os
import signal
import sqlite3
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import tiny_scenario, write_tiny_yaml

from swarmscan.center.store import FrameStore
from swarmscan.run_folder import RunFolder
from swarmscan.sim.truth_store import TruthStore


def _rows(db) -> int:
    try:
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=1) as c:
            return int(c.execute("SELECT COUNT(*) FROM frames").fetchone()[0])
    except sqlite3.Error:
        return 0


def test_killing_the_center_mid_flight_loses_no_stored_image(tmp_path):
    yml = write_tiny_yaml(tmp_path / "tiny.yaml", n_drones=1)
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "swarmscan.cli.main", "-q", "simulate", "--scenario", str(yml),
                             "--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    db = RunFolder(out).frames_db
    deadline = time.time() + 400
    while time.time() < deadline and proc.poll() is None and _rows(db) < 6:
        time.sleep(0.2)
    assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    with FrameStore(db, readonly=True) as store:
        frames = list(store.frames())
    assert len(frames) >= 6
    for f in frames:
        data = f.image_path.read_bytes()
        assert data[:2] == b"\xff\xd8" and data[-2:] == b"\xff\xd9", f.image_path


def _front_coverage(run: RunFolder, building_min, building_max) -> float:
    """Fraction of a grid on the true front facade seen by at least one stored image (true poses)."""
    truth = TruthStore(run.truth_db, readonly=True).frame_poses()
    with FrameStore(run.frames_db, readonly=True) as store:
        frames = list(store.frames())
    xs = np.linspace(building_min[0] + 0.2, building_max[0] - 0.2, 15)
    zs = np.linspace(0.3, building_max[2] - 0.3, 8)
    pts = np.array([[x, building_min[1], z] for x in xs for z in zs])
    seen = np.zeros(len(pts), bool)
    for f in frames:
        T = truth[(f.drone_id, f.seq)]
        uv, z = f.intrinsics.project(T.inverse().apply(pts))
        seen |= (z > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < f.intrinsics.width) & (uv[:, 1] >= 0) \
            & (uv[:, 1] < f.intrinsics.height)
    return float(seen.mean())


@pytest.mark.slow
def test_edge_detection_shortens_the_flight_when_bounds_are_too_large(tmp_path):
    from dataclasses import replace

    from swarmscan.pipeline.simulate import SimulationOptions, run_simulation
    from swarmscan.sim.world import build_world

    # the paper's plan: trimming shortens front, roof and back; a lone drone's side facades (trimming cannot
    # shorten them along y) would dilute the saving and double the flight (side trimming: tests/center)
    scenario = tiny_scenario(n_drones=1, rough_bounds_margin_m=2.5, side_facades=False)
    base = SimulationOptions()
    flights = {}
    for name, detect in (("off", False), ("on", True)):
        opts = replace(base, center=replace(base.center, detect_edges=detect))
        flights[name] = run_simulation(scenario, tmp_path / name, opts)
    on, off = flights["on"], flights["off"]
    assert on["events"].get("corner_detected", 0) + on["events"].get("roof_detected", 0) >= 1
    assert on["drones"]["d0"]["true_path_m"] < 0.9 * off["drones"]["d0"]["true_path_m"]
    assert on["drones"]["d0"]["finished"]
    box = build_world(scenario.world_config()).building_box
    assert _front_coverage(RunFolder(tmp_path / "on"), box.min, box.max) >= 0.97
