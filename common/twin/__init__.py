"""The twin's loop: the world the robot drives in, and the map that learns from it.

    truth      the robot simulator's radio world: the twin's prior map, changed by events (an access
               point off, moved, its power changed), log-normal shadowing and measurement noise
    calibrate  the gain-map service's fusion of the robot's measurements into the prior map
               (kriging of the residual), with the uncertainty it leaves

The planner sees neither the truth nor the measurements: only the maps the gain-map service publishes.
"""
