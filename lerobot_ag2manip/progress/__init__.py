"""Progress toward a goal in the agent-agnostic embedding: the per-frame table, its advantage and cache, and
the RA-BC export (``annotation``), and how well an encoder's progress follows the task (``consistency``,
the paper's Table II). The formula itself, shared with the proxy's reward, is ``encoder.objectives``'
``progress_fraction``."""
