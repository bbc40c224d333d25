# The paper's experiment (`paper`) with surveyed targets on the building: pairs of 0.8 m ArUco markers,
# two window columns apart (2.4 m), in each drone's part of the front facade, of the roof and of the back
# facade, their corners measured to 1 cm (a total station) and handed to the control center as the run
# folder's targets.json. They give the drones what nothing on board can: where they are in the world
# frame itself (the hand placement at the start, 0.3 m per axis, and the drift since).
# Facade plates stand 2 cm proud of the wall at 1.0-2.2 m, between the pilasters; roof plates lie on it.
extends: paper
name: paper-targets
description: The paper's section 4.2 experiment with surveyed target pairs (ground control points) on the front, roof and back.
world:
  target_survey_std_m: 0.01
  targets:
    - {id: 0, center_m: [7.2, -0.02, 1.6], facing: "-y", size_m: 0.8}
    - {id: 1, center_m: [9.6, -0.02, 1.6], facing: "-y", size_m: 0.8}
    - {id: 2, center_m: [26.4, -0.02, 1.6], facing: "-y", size_m: 0.8}
    - {id: 3, center_m: [28.8, -0.02, 1.6], facing: "-y", size_m: 0.8}
    - {id: 4, center_m: [45.6, -0.02, 1.6], facing: "-y", size_m: 0.8}
    - {id: 5, center_m: [48.0, -0.02, 1.6], facing: "-y", size_m: 0.8}
    - {id: 6, center_m: [7.2, 18.0, 30.01], facing: "+z", size_m: 0.8}
    - {id: 7, center_m: [10.2, 18.0, 30.01], facing: "+z", size_m: 0.8}
    - {id: 8, center_m: [27.0, 22.0, 30.01], facing: "+z", size_m: 0.8}
    - {id: 9, center_m: [30.0, 22.0, 30.01], facing: "+z", size_m: 0.8}
    - {id: 10, center_m: [47.0, 18.0, 30.01], facing: "+z", size_m: 0.8}
    - {id: 11, center_m: [50.0, 18.0, 30.01], facing: "+z", size_m: 0.8}
    - {id: 12, center_m: [7.2, 40.02, 1.6], facing: "+y", size_m: 0.8}
    - {id: 13, center_m: [9.6, 40.02, 1.6], facing: "+y", size_m: 0.8}
    - {id: 14, center_m: [26.4, 40.02, 1.6], facing: "+y", size_m: 0.8}
    - {id: 15, center_m: [28.8, 40.02, 1.6], facing: "+y", size_m: 0.8}
    - {id: 16, center_m: [45.6, 40.02, 1.6], facing: "+y", size_m: 0.8}
    - {id: 17, center_m: [48.0, 40.02, 1.6], facing: "+y", size_m: 0.8}
