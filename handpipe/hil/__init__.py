"""Hardware in the loop: replay trajectories on CAN hardware, safely."""
