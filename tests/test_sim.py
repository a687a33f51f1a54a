"""The four tasks as real MuJoCo envs: predicates, env checker, rendering, masks and bad input."""

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from lerobot_ag2manip.sim import scene
from lerobot_ag2manip.sim.env import Ag2ManipEnv
from lerobot_ag2manip.sim.render import RenderSettings
from lerobot_ag2manip.sim.scene import fr3_asset_paths
from lerobot_ag2manip.sim.tasks import get_task, register_task_file, task_names

TASKS = ["PushDrawer", "CloseCabinet", "PickBag", "MoveBasket"]


def test_builtin_tasks_are_registered():
    assert set(TASKS) <= set(task_names())


@pytest.mark.parametrize("task", TASKS)
def test_success_false_at_reset_true_when_solved(task):
    env = Ag2ManipEnv(task, obs_type="agent_pos")
    try:
        for seed in range(3):
            env.reset(seed=seed)
            assert not env.success(env.model, env.data, env.control_dt), (
                f"{task} solved at reset (seed {seed})"
            )
        m, d, spec = env.model, env.data, get_task(task)
        before = d.qpos.copy()
        env.set_solved_state()  # once: the state is then where the task file says
        for name, value in spec.solved.get("joints", {}).items():
            assert d.qpos[m.jnt_qposadr[m.joint(name).id]] == pytest.approx(value, abs=1e-12)
        for name, how in spec.solved.get("bodies", {}).items():
            adr = m.jnt_qposadr[m.body_jntadr[m.body(name).id]]
            if "offset" in how:
                np.testing.assert_allclose(d.qpos[adr : adr + 3], before[adr : adr + 3] + how["offset"])
            if "to_site" in how:
                np.testing.assert_allclose(d.xipos[m.body(name).id, :2], d.site(how["to_site"]).xpos[:2])
                assert d.qpos[adr + 2] == before[adr + 2]  # moved on the table, not lifted
        # A predicate with a hold time (PickBag) sees the state persist for a second of control steps.
        results = [env.success(m, d, env.control_dt) for _ in range(int(1.0 / env.control_dt))]
        assert results[-1], f"{task} not successful in its solved state"
    finally:
        env.close()


@pytest.mark.parametrize("task", TASKS)
def test_env_checker_passes(task):
    env = Ag2ManipEnv(task, cameras="front,left", image_height=64, image_width=64)
    try:
        check_env(env, skip_render_check=False)
    finally:
        env.close()


def test_randomisation_is_seeded_and_varies():
    env = Ag2ManipEnv("PickBag", obs_type="agent_pos")
    try:
        a = env.reset(seed=3)[0]["agent_pos"], env.data.qpos.copy()
        b = env.reset(seed=3)[0]["agent_pos"], env.data.qpos.copy()
        c = env.reset(seed=4)[0]["agent_pos"], env.data.qpos.copy()
    finally:
        env.close()
    np.testing.assert_array_equal(a[1], b[1])
    assert np.abs(a[1] - c[1]).max() > 1e-3


def test_observation_layout_and_agent_mask():
    env = Ag2ManipEnv("PushDrawer", cameras="front,left,right", image_height=96, image_width=112)
    try:
        obs, info = env.reset(seed=0)
        assert set(obs["pixels"]) == {"front", "left", "right"}
        assert obs["pixels"]["left"].shape == (96, 112, 3) and obs["pixels"]["left"].dtype == np.uint8
        assert obs["agent_pos"].shape == (8,)
        assert abs(obs["agent_pos"][7] - 0.08) < 0.005  # gripper starts open
        assert info["is_success"] is False
        masks = env.agent_masks()
        hidden = env.images(hide_agent=True)
        visible = obs["pixels"]
        for cam in ("front", "left", "right"):
            mask = masks[cam]
            assert mask.shape == (96, 112) and mask.dtype == bool
            assert 0.005 < mask.mean() < 0.6, f"agent covers {mask.mean():.3f} of {cam}"
            changed = np.any(visible[cam] != hidden[cam], axis=-1)
            # Hiding the agent changes its pixels (not all: white links over the white drawer stay white),
            # and nothing outside the mask.
            assert changed[mask].mean() > 0.6
            assert changed[~mask].mean() < 0.02
        depth = env.depths()["front"]
        assert depth.shape == (96, 112) and np.isfinite(depth).all() and 0.2 < depth.min() < depth.max() < 10
    finally:
        env.close()


def test_actions_move_the_robot_and_render_concatenates_cameras():
    env = Ag2ManipEnv("PushDrawer", cameras="front,left", image_height=64, image_width=64)
    try:
        obs, _ = env.reset(seed=0)
        target = obs["agent_pos"].copy()
        target[0] += 0.3
        target[7] = 0.0
        for _ in range(20):
            obs, reward, terminated, truncated, info = env.step(target)
        assert abs(obs["agent_pos"][0] - target[0]) < 0.02
        assert obs["agent_pos"][7] < 0.01
        assert env.render().shape == (64, 128, 3)
    finally:
        env.close()


def test_bad_input_errors_name_the_input():
    with pytest.raises(ValueError, match="unknown task 'OpenFridge'"):
        Ag2ManipEnv("OpenFridge")
    with pytest.raises(ValueError, match="unknown camera 'top'"):
        Ag2ManipEnv("PushDrawer", cameras="front,top")
    with pytest.raises(ValueError, match="image height=8"):
        RenderSettings(height=8)
    env = Ag2ManipEnv("PushDrawer", obs_type="agent_pos")
    try:
        obs, _ = env.reset(seed=0)
        action = np.append(obs["agent_pos"][:7], 0.04)
        with pytest.raises(ValueError, match=r"action\[fr3_joint3.pos\]=nan"):
            env.step(np.where(np.arange(8) == 2, np.nan, action))
        with pytest.raises(ValueError, match=r"action\[fr3_joint4.pos\]=0.5000 is outside"):
            env.step(np.where(np.arange(8) == 3, 0.5, action))
        with pytest.raises(ValueError, match="shape"):
            env.step(action[:7])
    finally:
        env.close()
    clipping = Ag2ManipEnv("PushDrawer", obs_type="agent_pos", action_bounds="clip")
    try:
        clipping.reset(seed=0)
        clipping.step(np.where(np.arange(8) == 3, 0.5, action))  # clipped, no error
    finally:
        clipping.close()


def test_a_new_yaml_spec_is_a_new_task_without_code(tmp_path):
    spec = get_task("PushDrawer")
    text = (
        f"name: PushDrawerWide\ndescription: push the wide-open drawer closed\nscene: {spec.scene}\n"
        "episode_steps: 50\nobject_body: cabinet\nobject_joint: drawer_slide\n"
        "start_joints: {drawer_slide: [0.24, 0.25]}\n"
        "success: {type: joint_within, joint: drawer_slide, target: 0.0, tolerance: 0.01}\n"
        "solved: {joints: {drawer_slide: 0.0}}\n"
    )
    (tmp_path / "wide.yaml").write_text(text)
    register_task_file(tmp_path / "wide.yaml")
    env = Ag2ManipEnv("PushDrawerWide", obs_type="agent_pos")
    try:
        env.reset(seed=0)
        q = env.data.qpos[env.model.jnt_qposadr[env.model.joint("drawer_slide").id]]
        assert 0.235 <= q <= 0.25
        assert env.task_description == "push the wide-open drawer closed"
    finally:
        env.close()


def test_a_scene_of_ones_own_includes_the_shipped_table_unless_its_folder_has_one(tmp_path):
    scene_text = (scene.ASSETS_DIR / "push_drawer.xml").read_text()
    assert '<include file="workspace.xml"/>' in scene_text
    (tmp_path / "mine.xml").write_text(scene_text)
    assert scene.load_scene_spec(tmp_path / "mine.xml").compile().ncam == 3  # the shipped front/left/right
    workspace = (scene.ASSETS_DIR / "workspace.xml").read_text()
    extra = '<camera name="top" pos="0.5 0 2" xyaxes="1 0 0 0 1 0"/>'
    (tmp_path / "workspace.xml").write_text(workspace.replace("</worldbody>", extra + "</worldbody>"))
    assert scene.load_scene_spec(tmp_path / "mine.xml").compile().camera("top").id >= 0


def test_simplified_meshes_are_kept_on_disk_by_content(tmp_path, monkeypatch):
    """Every process that builds a scene (each lerobot-eval env worker) reads the FR3's simplified meshes
    back instead of parsing and simplifying them again; an unreadable file is computed again."""
    monkeypatch.setenv("AG2MANIP_CACHE", str(tmp_path))
    mesh = fr3_asset_paths()[1] / "link1_vis.obj"
    expected = scene._simplify_obj(mesh, 0.15)
    try:
        for corrupt in (False, False, True):
            scene._decimated_obj.cache_clear()
            files = list((tmp_path / "meshes").glob("link1_vis-*.npz"))
            if corrupt:
                files[0].write_bytes(b"half a file")
            got = scene._decimated_obj(mesh, 0.15)
            for a, b in zip(got, expected, strict=True):
                assert a.dtype == b.dtype and np.array_equal(a, b)
            assert len(list((tmp_path / "meshes").iterdir())) == 1  # one file, no partial left
    finally:
        scene._decimated_obj.cache_clear()
