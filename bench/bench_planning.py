"""Planning time for 1 to 50 drones on the paper's 300 x 200 x 50 m building (Tello-class drones).

Run: .venv/bin/python bench/bench_planning.py [--split-by-battery] [--repeat N]
Prints one row per fleet size: planning time (best of N), waypoints, longest path, feasibility, and the
time of the exports (mission.json text and QGroundControl .plan files).
"""

from __future__ import annotations

import argparse
import time

from swarmscan.geometry import Box3
from swarmscan.planning import PlanRequest, plan_mission
from swarmscan.planning.mission import mission_to_json
from swarmscan.planning.qgc_export import GeoOrigin, mission_plans

FLEETS = (1, 2, 3, 4, 5, 8, 10, 15, 20, 30, 40, 50)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--split-by-battery", action="store_true", help="plan sub-sub-area sorties")
    ap.add_argument("--repeat", type=int, default=3, help="best of N runs (default 3)")
    ap.add_argument("--distance", type=float, default=10.0, help="D, metres (default 10)")
    args = ap.parse_args()
    building = Box3.from_size((300.0, 200.0, 50.0))
    print(f"300 x 200 x 50 m, D = {args.distance:g} m, overlap 0.4, G = 2 m, 8 m/s, 780 s battery (6240 m), "
          f"pinhole 90x60 deg{', split by battery' if args.split_by_battery else ''}")
    print(f"{'drones':>6} {'plan, ms':>9} {'export, ms':>10} {'waypoints':>10} {'sorties':>8} {'longest, m':>11} "
          f"{'images':>7} {'min sep, m':>10} {'feasible':>8}")
    for n in FLEETS:
        req = PlanRequest(building, n, speed_mps=8.0, distance_m=args.distance, overlap=0.4, battery_s=780.0,
                          gap_m=2.0, split_by_battery=args.split_by_battery)
        best = float("inf")
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            m = plan_mission(req)
            best = min(best, time.perf_counter() - t0)
        t0 = time.perf_counter()
        mission_to_json(m)
        mission_plans(m, GeoOrigin())
        t_export = time.perf_counter() - t0
        longest = max(max(d.sortie_lengths_m) for d in m.drones)
        sep = m.deconfliction["min_separation_m"]
        print(f"{n:6d} {best * 1e3:9.1f} {t_export * 1e3:10.1f} {sum(len(d.waypoints) for d in m.drones):10d} "
              f"{sum(d.n_sorties for d in m.drones):8d} {longest:11.0f} {sum(d.n_images for d in m.drones):7d} "
              f"{(f'{sep:10.2f}' if sep != float('inf') and sep is not None else '       n/a')} "
              f"{'yes' if m.feasible else 'no':>8}")


if __name__ == "__main__":
    main()
