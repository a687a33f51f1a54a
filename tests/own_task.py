"""A task of one's own for tests: the PushDrawer cabinet under another name, as a user writes it (its own YAML
and MJCF in one folder, no expert plan, no hand)."""

from pathlib import Path

import yaml

from lerobot_ag2manip.sim import tasks
from lerobot_ag2manip.sim.scene import ASSETS_DIR

FIELDS = ("episode_steps", "object_body", "object_joint", "randomize", "start_joints", "success", "solved")


def write_own_task(folder: Path, name: str = "MyDrawer", scene_edit=None, **changes) -> Path:
    """``folder/<name>.yaml`` and its MJCF; ``changes`` replace YAML fields (None removes one) and
    ``scene_edit`` rewrites the MJCF text."""
    scene = (ASSETS_DIR / "push_drawer.xml").read_text()  # its <include file="workspace.xml"/> as it is
    if scene_edit is not None:
        scene = scene_edit(scene)
    (folder / f"{name}.xml").write_text(scene)
    spec = tasks.get_task("PushDrawer")
    own = {"name": name, "description": "close my drawer", "scene": f"{name}.xml"}
    own |= {field: _plain(getattr(spec, field)) for field in FIELDS}
    for key, value in changes.items():
        if value is None:
            own.pop(key)
        else:
            own[key] = value
    (folder / f"{name}.yaml").write_text(yaml.safe_dump(own))
    return folder / f"{name}.yaml"


def _plain(value):
    """Mappings and tuples of a frozen spec as the plain dicts and lists YAML writes."""
    if hasattr(value, "items"):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value
