"""
Imported by the batch engine's forkserver: loads the compiled kernel once, there.

Every worker process is forked from that server, so each starts with the kernel in memory
instead of loading it from the cache itself (which a tuning run, creating a pool per
generation, would pay again and again). Silent: the parent has already warned if needed.
"""

from pneu_teleop.core.batch_jit import kernel

kernel(quiet=True)
