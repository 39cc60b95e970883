"""The optional compiled kernel of companion/stream (companion/stream/_kernel.c): the ingestion's
gyro and accel columns (imu.py) and the turn integrator's per-block rotation vectors (turn.py),
each tested equal to its numpy reference beside it. One switch for both (companion._kernels)."""

from companion._kernels import Kernel

KERNEL = Kernel("companion.stream._kernel", ("columns", "theta_blocks"))
