# `small` with three surveyed ArUco markers of 0.6 m on its front facade, not on one line (two at 1.4 m between
# the ground-floor windows, one at 3.7 m on the brick): enough for the photogrammetry to be put on them
# (stage `georeference`) and for the drones to take target fixes. `swarmscan demo --scenario small-targets` runs
# every after-the-flight product (docs/localization.md, "After the flight").
extends: small
name: small-targets
description: The small building with three surveyed targets on its front facade.
world:
  targets:
    - {id: 0, center_m: [1.2, -0.02, 1.4], facing: "-y", size_m: 0.6}
    - {id: 1, center_m: [3.6, -0.02, 1.4], facing: "-y", size_m: 0.6}
    - {id: 2, center_m: [3.9, -0.02, 3.7], facing: "-y", size_m: 0.6}
