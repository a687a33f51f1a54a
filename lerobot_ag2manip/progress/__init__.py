"""Progress toward a goal in the agent-agnostic embedding, in one home: the per-frame table, its cache and the
RA-BC export (``annotation``), the advantage and the AWR sample weights with their normalisations
(``weights``), and how well an encoder's progress follows the task (``consistency``, the paper's Table II).
The formula itself, shared with the proxy's reward, is ``encoder.objectives``' ``progress_fraction``."""
