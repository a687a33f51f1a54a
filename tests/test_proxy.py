"""The proxy agent: grasp detection, the phase switch, the attached force, reward images, the batched visual
reward, the trajectory file, PPO and the ``ag2manip-train-proxy`` CLI."""

import json
import time

import mujoco
import numpy as np
import pytest
import torch
from cli import run_cli
from PIL import Image
from stable_baselines3.common.vec_env import DummyVecEnv

from lerobot_ag2manip.encoder.configuration_encoder import EncoderConfig
from lerobot_ag2manip.encoder.modeling_encoder import default_encoder_dir, random_encoder
from lerobot_ag2manip.encoder.objectives import check_goal_differs, visual_reward
from lerobot_ag2manip.images import read_goal_image
from lerobot_ag2manip.proxy.config import EncoderSettings, PPOSettings, TrainProxyConfig
from lerobot_ag2manip.proxy.env import EXPLORATION, INTERACTION, RELEASED, ProxyEnv, ProxySettings
from lerobot_ag2manip.proxy.grasps import draw_grasps, load_grasps
from lerobot_ag2manip.proxy.reward import VisualRewardVecEnv, effort_rewards, reach_rewards
from lerobot_ag2manip.proxy.scripted import ScriptedProxy, run_scripted_episode, scripted_trajectory
from lerobot_ag2manip.proxy.train import (
    CHECKPOINT,
    CONFIRM_GAP,
    LEARNING_WINDOW,
    LEGACY_IDENTITY,
    RUN_IDENTITY,
    TrainingProgress,
    check_resumable,
    train_proxy,
)
from lerobot_ag2manip.proxy.trajectory import ProxyTrajectory, TrajectoryRecorder
from lerobot_ag2manip.sim.scene import ASSETS_DIR, GRIPPER_MAX_WIDTH
from lerobot_ag2manip.sim.tasks import register_task_file, task_names

TASKS = ["PushDrawer", "CloseCabinet", "PickBag", "MoveBasket"]


@pytest.fixture(scope="module")
def cache(run_cache):
    return run_cache / "grasps"


@pytest.fixture(scope="module")
def encoder_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("proxy-encoder")
    random_encoder(EncoderConfig(embedding_dim=64, image_size=64), seed=0).save_pretrained(root / "encoder")
    return root / "encoder"


def make_env(task, cache, **kwargs):
    return ProxyEnv(task, cache_dir=cache, **kwargs)


@pytest.mark.parametrize("task", TASKS)
def test_grasps_lie_on_the_moving_body_and_are_cached(task, cache):
    env = make_env(task, cache, render_reward=False)
    files = list(cache.glob(f"{task}-seed0-*.json"))
    assert len(files) == 1
    assert load_grasps(files[0]) == env.grasps
    env.reset(seed=0)
    m, d = env.model, env.data
    for grasp in env.grasps:
        assert grasp.body in env.attachable
        assert 0.006 <= grasp.width <= GRIPPER_MAX_WIDTH + 1e-9
        pos, rot = grasp.world_pose(m, d)
        np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-6)
        # Both jaw contacts touch the body: each is within 5 mm of one of its geoms.
        geoms = np.flatnonzero(m.geom_bodyid == m.body(grasp.body).id)
        m.geom_size[env.proxy_geom, 0] = 1e-4  # the sphere as a probe point
        for contact in (pos - rot[:, 1] * grasp.width / 2, pos + rot[:, 1] * grasp.width / 2):
            _place_sphere(env, contact)
            gap = min(mujoco.mj_geomDistance(m, d, g, env.proxy_geom, 0.1, None) for g in geoms)
            assert gap < 0.005, (task, grasp, gap)
        m.geom_size[env.proxy_geom, 0] = env.settings.radius
    again = make_env(task, cache, render_reward=False)  # from the cache: same grasps, no new file
    assert again.grasps == env.grasps and len(list(cache.glob(f"{task}-seed0-*.json"))) == 1
    image = env.render()
    assert not np.array_equal(draw_grasps(image, m, d, env.camera, env.grasps), image)


def _place_sphere(env, point):
    env.data.qpos[env.proxy_qpos] = point
    mujoco.mj_kinematics(env.model, env.data)


def test_a_scene_without_graspable_objects_is_refused(tmp_path, cache, monkeypatch):
    from lerobot_ag2manip.sim import tasks

    task_names()  # load the built-in tasks, then register the crate in a copy the test throws away
    monkeypatch.setattr(tasks, "_REGISTRY", dict(tasks._REGISTRY))
    scene = tmp_path / "big_box.xml"
    scene.write_text(
        f"""<mujoco><include file="{ASSETS_DIR / "workspace.xml"}"/><worldbody>
        <body name="crate" pos="0.55 0 0.151"><freejoint name="crate_free"/>
        <geom name="crate" type="box" size="0.15 0.15 0.15" mass="2"/></body></worldbody></mujoco>"""
    )
    spec = tmp_path / "big_box.yaml"
    spec.write_text(
        "name: BigCrate\ndescription: push the crate\nscene: big_box.xml\nepisode_steps: 100\n"
        "object_body: crate\nobject_joint: crate_free\n"
        "success: {type: lifted_and_held, body: crate, height: 0.1, hold_s: 0.5}\n"
        "solved: {bodies: {crate: {offset: [0, 0, 0.1]}}}\n"
    )
    register_task_file(spec)
    with pytest.raises(ValueError, match="no interactable region found"):
        make_env("BigCrate", cache)


def test_phase_switches_and_attaches_exactly_on_entering_a_region(cache):
    env = make_env("PushDrawer", cache, settings=ProxySettings(max_delta=0.01), render_reward=False)
    env.reset(seed=3)
    eq = env.attach_eq["drawer"]
    r_int = env.settings.interact_radius
    switched = None
    for t in range(env.settings.episode_steps):
        goal = env.grasp_positions()[0]
        phase_before = env.phase
        _, _, _, _, info = env.step(np.clip((goal - env.sphere_position()) / 0.01, -1, 1))
        nearest = np.linalg.norm(env.grasp_positions() - env.sphere_position(), axis=1)
        if phase_before == EXPLORATION and info["phase"] == EXPLORATION:
            assert nearest.min() > r_int and env.data.eq_active[eq] == 0
        if info["entered_interaction"]:
            assert switched is None, "entered the interaction phase twice"
            switched = t
            assert nearest.min() <= r_int and info["phase"] == INTERACTION
            assert info["grasp"] == int(np.argmin(nearest)) and env.data.eq_active[eq] == 1
            # Entered at the physics substep of crossing r_int, not at the end of the control step.
            assert r_int - 0.002 < env.attach_distance <= r_int
    assert switched is not None and switched > 3  # it had to fly there first
    # The constraint drew the sphere onto the grasp point (no teleport: it took physics steps).
    assert np.linalg.norm(env.grasp_positions()[env.grasp_index] - env.sphere_position()) < 0.025


@pytest.mark.parametrize("task", TASKS)
def test_the_attached_force_solves_each_task(task, cache):
    env = make_env(task, cache, render_reward=False)
    infos = run_scripted_episode(env, seed=5, policy=ScriptedProxy())
    moved = np.linalg.norm(infos[-1]["object_state"] - infos[-1]["start_state"])
    assert moved > 0.1 and infos[-1]["is_success"], (task, moved)
    assert all(i["phase"] == INTERACTION for i in infos[-10:])
    # The sphere sits on the grasp it holds (weld or connect), not somewhere near it.
    assert np.linalg.norm(env.grasp_positions()[env.grasp_index] - env.sphere_position()) < 0.02
    held = env.model.body(env.grasps[env.grasp_index].body).id
    carried = env.attachable[env.grasps[env.grasp_index].body]  # a free body: weight carried, motion damped
    assert env.model.body_gravcomp[held] == float(carried)
    assert env.model.dof_damping[env.proxy_dof].tolist() == [env.settings.carry_damping * carried] * 3
    env.reset(seed=6)
    assert env.model.body_gravcomp[held] == 0.0 and not env.model.dof_damping[env.proxy_dof].any()


@pytest.mark.parametrize("share", [1.0, 0.5])
def test_a_held_basket_stays_where_it_is_let_be_only_when_its_whole_weight_is_carried(share, cache):
    """``carry_gravcomp``: lifted for 0.2 s, then let be 4 s (no force), a held basket whose whole weight the
    sphere carries stays up; with half of it carried it sinks back onto the table, and the scripted proxy
    (which holds the rest of the weight up) still solves the task."""
    env = make_env("MoveBasket", cache, render_reward=False, settings=ProxySettings(carry_gravcomp=share))
    env.reset(seed=0)
    basket, table_z = env.object_body, float(env.data.xpos[env.object_body, 2])
    policy = ScriptedProxy()
    while env.phase == EXPLORATION:
        env.step(policy.act(env))
    assert env.model.body_gravcomp[basket] == share
    for _ in range(3):
        env.step(np.array([0.0, 0.0, 1.0]))
    lifted = float(env.data.xpos[basket, 2])
    assert lifted > table_z + 0.08, lifted
    for _ in range(60):  # at about (1 - share) m g / carry_damping = 4.9 cm/s for half the weight
        env.step(np.zeros(3))
    let_be = float(env.data.xpos[basket, 2])
    if share == 1.0:
        assert abs(let_be - lifted) < 0.02, (lifted, let_be)
    else:
        assert abs(let_be - table_z) < 0.01, (table_z, let_be)
    assert run_scripted_episode(env, seed=5, policy=policy)[-1]["is_success"]


def test_the_release_action_lets_go_for_good_after_its_steps_and_the_basket_settles(cache):
    """``release_steps``: a fourth action opens the grip by a / n per held step; fully open, the proxy lets go
    of the basket (lifted 15 cm up), which falls and comes to rest on the table; nothing after that (a full
    force, a re-entry of the region) touches it again."""
    n = 8
    env = make_env("MoveBasket", cache, render_reward=False, settings=ProxySettings(release_steps=n))
    assert env.action_space.shape == (4,)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"proxy action has shape \(3,\): expected \(4,\)"):
        env.step(np.zeros(3))
    basket, table_z = env.object_body, float(env.data.xpos[env.object_body, 2])
    policy = ScriptedProxy()
    while env.phase == EXPLORATION:
        obs, *_ = env.step(np.append(policy.act(env)[:3], 1.0))  # opening while exploring does nothing
    assert obs[-1] == 0.0 and env.grip_open == 0.0
    for _ in range(3):
        env.step(np.array([0.0, 0.0, 1.0, -1.0]))
    assert float(env.data.xpos[basket, 2]) > table_z + 0.12
    for k in range(1, n + 1):
        obs, *_ = env.step(np.array([0.0, 0.0, 0.0, 1.0]))
        assert obs[-1] == pytest.approx(k / n)
        assert env.phase == (RELEASED if k == n else INTERACTION), k
    assert not env.data.eq_active.any() and env.model.body_gravcomp[basket] == 0.0
    assert not env.model.dof_damping[env.proxy_dof].any()
    sphere = env.sphere_position()
    for _ in range(30):
        _, _, _, _, info = env.step(np.ones(4))
    assert info["phase"] == RELEASED and info["effort"] == 0.0 and info["reach_gap"] == (0.0, 0.0)
    assert abs(float(env.data.xpos[basket, 2]) - table_z) < 0.005
    assert np.linalg.norm(env.data.cvel[basket, 3:]) < 1e-3  # at rest
    assert np.linalg.norm(env.sphere_position() - sphere) < 0.01  # the sphere stayed where it let go
    # The scripted proxy lets go once the basket is on the zone; it then rests there to the end.
    trajectory = scripted_trajectory(env, seed=5)
    assert trajectory.success and trajectory.actions.shape == (env.settings.episode_steps, 4)
    assert trajectory.release_row is not None
    assert (trajectory.phase[trajectory.release_row :] == RELEASED).all()
    assert ProxyTrajectory(**{**trajectory.__dict__}).release_row == trajectory.release_row
    with pytest.raises(ValueError, match="release_steps=-1: expected an int >= 0"):
        ProxySettings(release_steps=-1)


def test_the_effort_term_charges_only_the_force_on_a_held_object(cache):
    env = make_env("MoveBasket", cache, render_reward=False)
    env.reset(seed=0)
    policy, reach = ScriptedProxy(), []
    while env.phase == EXPLORATION:
        reach.append(env.step(policy.act(env))[4])
    assert [info["effort"] for info in reach] == [0.0] * len(reach)  # moving the sphere costs nothing
    held = env.step(np.array([0.6, 0.0, 0.8]))[4]  # |a| = 1: the largest force
    pushed_harder = env.step(np.array([1.0, 1.0, 1.0]))[4]  # clipped to max_force: no dearer
    let_be = env.step(np.zeros(3))[4]
    assert [held["effort"], pushed_harder["effort"], let_be["effort"]] == pytest.approx([1.0, 1.0, 0.0])
    assert effort_rewards([reach[0], held], 2.0).tolist() == [0.0, -2.0]
    with pytest.raises(ValueError, match="effort_cost=-1.0: expected >= 0"):
        TrainProxyConfig(reward="oracle", effort_cost=-1.0)


def test_the_proxy_env_is_a_registered_gymnasium_env(cache, monkeypatch):
    import gymnasium as gym

    monkeypatch.setenv("AG2MANIP_CACHE", str(cache.parent))
    env = gym.make("Ag2ManipProxy/PushDrawer-v0", cache_dir=cache, render_reward=False)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs) and obs.shape == (16,)
    steps = 0
    truncated = False
    while not truncated:
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        steps += 1
    assert steps == 75 and not terminated and info["phase"] in (EXPLORATION, INTERACTION)
    env.close()


def test_static_frames_are_reused_only_while_nothing_moves(cache):
    env = make_env("MoveBasket", cache)
    infos = run_scripted_episode(env, seed=1)
    reference = make_env("MoveBasket", cache, reuse_static_frames=False)
    policy = ScriptedProxy()
    reference.reset(seed=1)
    last = reference.start_image()
    for info in infos:
        _, _, _, _, ref = reference.step(policy.act(reference))
        shown = last if info["reward_image"] is None else info["reward_image"]
        # A reused frame differs from a fresh render by at most a few pixels' rounding.
        assert np.mean(shown != ref["reward_image"]) < 0.002
        last = shown
    reused = sum(info["reward_image"] is None for info in infos)
    moving = sum(info["phase"] == INTERACTION for info in infos)
    assert reused >= 3 and moving > 20  # reused while flying (and at rest on the target), fresh while carried


def test_the_sphere_never_appears_in_reward_images(cache):
    env = make_env("PickBag", cache)
    env.reset(seed=0)
    views, rewards = [], []
    for point in ([0.45, 0.15, 0.3], [0.45, -0.15, 0.3]):  # free space in the front camera's view
        _place_sphere(env, point)
        views.append(env.render())
        rewards.append(env.reward_image())
        assert env.renderer.agent_mask(env.data, env.camera).any()
    assert not np.array_equal(views[0], views[1])
    np.testing.assert_array_equal(rewards[0], rewards[1])


def test_reward_increases_along_a_scripted_successful_trajectory(cache):
    encoder = random_encoder(EncoderConfig(embedding_dim=64, image_size=64), seed=0)
    env = make_env("PushDrawer", cache)
    goal = env.goal_image(seed=0)
    env.reuse_static_frames = False  # every step's own image
    infos = run_scripted_episode(env, seed=2)
    assert infos[-1]["is_success"]
    with torch.no_grad():
        z = encoder.embed(np.stack([i["reward_image"] for i in infos]))
        z0, zg = encoder.embed(env.start_image()[None]), encoder.embed(goal[None])
        reward = visual_reward(z, z0.expand_as(z), zg.expand_as(z), "shaped").numpy()
    assert abs(reward[0]) < 0.2
    assert reward[-10:].mean() > reward[:5].mean() + 1.0
    interaction = [t for t, i in enumerate(infos) if i["phase"] == INTERACTION]
    assert reward[interaction[0] + 5] > reward[interaction[0] - 1]


def test_goal_image_leaves_the_episode_as_it_was(cache):
    grasps = make_env("PushDrawer", cache, render_reward=False).grasps
    envs = [ProxyEnv("PushDrawer", grasps=grasps, render_reward=False) for _ in range(2)]
    policy = ScriptedProxy()
    for env in envs:
        env.reset(seed=3)
    for t in range(30):  # into the interaction phase
        if t == 25:
            envs[0].goal_image(seed=0)
        actions = [policy.act(env) for env in envs]
        for env, action in zip(envs, actions, strict=True):
            env.step(action)
    probe, twin = envs
    assert probe.phase == twin.phase == INTERACTION and probe.t == twin.t == 30
    assert probe.grasp_index == twin.grasp_index
    np.testing.assert_array_equal(probe.data.qpos, twin.data.qpos)


def test_rewards_are_batched_per_env_with_each_episodes_own_beta(cache):
    """A cosine encoder is scored in cosine, and an auto-reset episode gets its own start's beta."""
    encoder = random_encoder(EncoderConfig(embedding_dim=64, image_size=64, similarity="cosine"), seed=0)
    grasps = make_env("PushDrawer", cache, render_reward=False).grasps
    settings = ProxySettings(episode_steps=12)
    steps = 30
    venv = DummyVecEnv([lambda: ProxyEnv("PushDrawer", settings=settings, grasps=grasps) for _ in range(3)])
    venv.seed(7)
    probe = venv.envs[0]
    goal = probe.goal_image(0)
    wrapped = VisualRewardVecEnv(venv, encoder, goal, "shaped", precision="fp32")
    wrapped.reset()
    policy = ScriptedProxy()
    with torch.no_grad():
        z_goal = encoder.embed(goal[None])
    resets = moved = 0
    for _ in range(steps):  # flying (static frames), then pushing the drawer (fresh ones); two auto-resets
        _, rewards, dones, infos = wrapped.step(np.stack([policy.act(e) for e in venv.envs]))
        for env, r, done in zip(venv.envs, rewards, dones, strict=True):
            with torch.no_grad():
                z_start = encoder.embed(env.start_image()[None])
                z = encoder.embed(env.reward_image()[None])
            if done:  # the env already shows its next episode: the wrapper must hold that start now
                resets += 1
                assert torch.allclose(wrapped.z_start[venv.envs.index(env)], z_start[0], atol=1e-5)
                continue
            expected = visual_reward(z, z_start, z_goal, "shaped", kind="cosine")
            moved += abs(float(expected) - float(visual_reward(z, z_start, z_goal, "shaped"))) > 0.01
            # batch vs single forward passes, and a reused frame vs a fresh render of a still scene (bodies
            # within STATIC_TOLERANCE = 10 um: a pixel edge may still flip, ~0.1 % of the shaped reward)
            assert r == pytest.approx(float(expected), rel=5e-3, abs=1e-3)
    assert resets == 3 * 2 and moved > 5  # where the drawer moved, L2 would have scored it differently
    assert "reward_image" not in infos[0]
    assert 1 + 3 + 3 * 5 < wrapped.frames_encoded < 1 + 3 + 3 * steps  # static frames reused while flying
    starts = wrapped.z_start
    assert not torch.allclose(starts[0], starts[1])  # different seeds, different starts, different beta


@pytest.mark.parametrize("out_of_bounds", ["worst", "image"])
def test_a_frame_whose_object_left_the_bounds_scores_the_worst_reward(cache, out_of_bounds):
    """MoveBasket's basket, lifted out of the workspace and the reward camera's view, or carried in view to
    the far end of the table, would be scored by a picture that does not show it where a robot could act;
    under ``out_of_bounds="worst"`` such a frame gets the floor, -1, and only such a frame."""
    encoder = random_encoder(EncoderConfig(embedding_dim=64, image_size=64), seed=0)
    grasps = make_env("MoveBasket", cache, render_reward=False).grasps
    venv = DummyVecEnv([lambda: ProxyEnv("MoveBasket", grasps=grasps) for _ in range(3)])
    venv.seed(3)
    wrapped = VisualRewardVecEnv(
        venv, encoder, venv.envs[0].goal_image(0), "shaped", out_of_bounds=out_of_bounds
    )
    wrapped.reset()
    for env, place in zip(venv.envs[1:], ([0.5, 0.0, 3.0], [1.3, 0.0, 0.05]), strict=True):
        free = env.model.joint(env.task_spec.object_joint).qposadr[0]
        env.data.qpos[free : free + 3] = place  # 3 m above the table; on the far end, 0.3 m past the box
        mujoco.mj_forward(env.model, env.data)
    _, rewards, _, infos = wrapped.step(np.zeros((3, 3)))
    assert [info["objects_in_bounds"] for info in infos] == [True, False, False]
    assert [env.objects_in_view() for env in venv.envs] == [True, False, True]
    assert rewards[0] > -1.0  # the shaped transform's floor is never reached by a picture
    assert (rewards[1:] == -1.0).tolist() == [out_of_bounds == "worst"] * 2


def test_the_reach_term_is_potential_based_and_ends_at_the_attachment(cache):
    """gamma Phi(s') - Phi(s), Phi = -c x the gap to the nearest region: positive while the scripted sphere
    closes in, zero once attached, and with gamma = 1 its sum over the reach is c x the gap it closed."""
    env = make_env("PushDrawer", cache, render_reward=False)
    env.reset(seed=0)
    policy, infos = ScriptedProxy(), []
    for _ in range(40):
        infos.append(env.step(policy.act(env))[-1])
    attached = next(t for t, info in enumerate(infos) if info["phase"] == INTERACTION)
    reach = reach_rewards(infos, 2.0, 1.0)
    first_gap = infos[0]["reach_gap"][0]
    assert first_gap > 0.2 and infos[attached]["reach_gap"][1] == 0.0
    assert reach[: attached + 1].sum() == pytest.approx(2.0 * first_gap, rel=1e-5)
    assert (reach[:attached] > 0).mean() > 0.8 and np.all(reach[attached + 1 :] == 0)
    assert np.all(reach_rewards(infos, 0.0, 0.99) == 0)


def test_trajectory_file_round_trips(tmp_path, cache):
    env = make_env("CloseCabinet", cache, render_reward=False)
    policy, recorder = ScriptedProxy(), TrajectoryRecorder()
    env.reset(seed=4)
    recorder.record(env)
    for _ in range(env.settings.episode_steps):
        action = policy.act(env)
        env.step(action)
        recorder.record(env, action)
    traj = recorder.finish(env, 4, np.linspace(0, 1, env.settings.episode_steps))
    path = traj.save(tmp_path / "trajectory.npz")
    loaded = ProxyTrajectory.load(path)
    for name in ("sphere_pos", "phase", "grasp", "body_pos", "body_quat", "joint_qpos", "actions", "rewards"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(traj, name))
    assert loaded.grasps == env.grasps and loaded.attached_grasp == env.grasps[env.grasp_index]
    assert loaded.success and loaded.success_step is not None and loaded.body_names == ["door"]
    assert loaded.joint_qpos[0, 0] > 1.0 and abs(loaded.joint_qpos[-1, 0]) < 0.1  # the door closed
    (tmp_path / "broken.npz").write_bytes(path.read_bytes()[:100])
    with pytest.raises(ValueError, match="not a readable trajectory"):
        ProxyTrajectory.load(tmp_path / "broken.npz")
    with pytest.raises(ValueError, match="sphere_pos has shape"):
        ProxyTrajectory(**{**loaded.__dict__, "sphere_pos": loaded.sphere_pos[:-1]})


def test_bad_inputs_are_refused_before_training(tmp_path, cache, encoder_dir, monkeypatch):
    monkeypatch.setenv("AG2MANIP_CACHE", str(cache.parent))
    env = make_env("PushDrawer", cache, render_reward=False)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="proxy action"):
        env.step([np.nan, 0, 0])
    with pytest.raises(ValueError, match="unknown camera"):
        ProxyEnv("PushDrawer", camera="top", cache_dir=cache)
    Image.new("RGBA", (64, 64)).save(tmp_path / "rgba.png")
    with pytest.raises(ValueError, match="expected RGB"):
        read_goal_image(tmp_path / "rgba.png", (64, 64, 3), resize=True)
    Image.new("RGB", (96, 64)).save(tmp_path / "wide.png")
    with pytest.raises(ValueError, match="same aspect ratio"):
        read_goal_image(tmp_path / "wide.png", (64, 64, 3), resize=True)
    Image.new("RGB", (128, 128), (10, 20, 30)).save(tmp_path / "big.png")
    assert read_goal_image(tmp_path / "big.png", (64, 64, 3), resize=True).shape == (64, 64, 3)
    with pytest.raises(ValueError, match="expected the camera's 64x64"):
        read_goal_image(tmp_path / "big.png", (64, 64, 3))
    z = torch.ones(2, 8)
    with pytest.raises(ValueError, match="beta"):
        check_goal_differs(z, z[:1], "l2")
    assert TrainProxyConfig(reward="shaped").encoder.path == "default"  # the shipped encoder, logged
    with pytest.raises(ValueError, match="reward_precision='fp16': expected one of"):
        TrainProxyConfig(reward_precision="fp16")
    with pytest.raises(ValueError, match="torch_threads=0: expected at least 1"):
        TrainProxyConfig(torch_threads=0)
    with pytest.raises(ValueError, match="out_of_bounds='hide': expected one of"):
        TrainProxyConfig(out_of_bounds="hide")
    with pytest.raises(ValueError, match="reach_shaping=-1.0: expected >= 0"):
        TrainProxyConfig(reach_shaping=-1.0)
    with pytest.raises(ValueError, match="does not load"):
        train_proxy(
            TrainProxyConfig(encoder=EncoderSettings(str(tmp_path / "nowhere")), output_dir=tmp_path / "o")
        )
    # A goal image showing the start itself: refused with the beta explanation, before any PPO step.
    start = ProxyEnv("PushDrawer", cache_dir=cache)
    start.reset(seed=0)
    Image.fromarray(start.start_image()).save(tmp_path / "start.png")
    with pytest.raises(ValueError, match="beta"):
        train_proxy(
            TrainProxyConfig(
                encoder=EncoderSettings(str(encoder_dir)),
                goal_image=tmp_path / "start.png",
                output_dir=tmp_path / "o",
            )
        )
    assert not (tmp_path / "o" / "policy.zip").exists()


@pytest.mark.slow
def test_train_proxy_learns_with_the_visual_reward_and_resumes_through_the_cli(tmp_path, cache, monkeypatch):
    """The shipped encoder's reward teaches PushDrawer in 7,200 steps: 4,800 in-process, then the CLI resumes
    the checkpoint to 7,200 (seed 1; the untrained policy's first iterations: no success). An untrained
    ResNet-18 does as well on this task (BENCHMARKS.md, "The floor succeeds where ours does"), so the floor
    here is the untrained policy. Then reruns with another task or learner are refused."""
    monkeypatch.setenv("AG2MANIP_CACHE", str(cache.parent))
    out = tmp_path / "cli"
    common = dict(
        task="PushDrawer", camera="left", seed=1, encoder=EncoderSettings("default"), output_dir=out,
        eval_episodes=4, stop_success_rate=1.01, checkpoint_every=1,
    )  # fmt: skip
    # Every iteration calls for the deterministic evaluation here, and only 100 % would confirm a stop: the
    # untrained policy's first iteration is checked (and fails); the next check would be 3 iterations later.
    checked = {**common, "stop_success_rate": 0.0, "confirm_success_rate": 1.0}
    first = train_proxy(TrainProxyConfig(total_steps=3600, **checked))
    history = json.loads((out / "history.json").read_text())
    assert [row.get("eval_success_rate") for row in history] == [0.0, None, None]
    assert first["stopped_by"] == "steps" and first["steps"] == 3600
    scratch = tmp_path / "tmp"  # the child's temporary folder: PPO leaves nothing in it
    scratch.mkdir()
    monkeypatch.setenv("TMPDIR", str(scratch))
    proc = run_cli(
        [
            "ag2manip-train-proxy",
            "--task=PushDrawer",
            "--camera=left",
            "--seed=1",
            "--encoder.path=default",
            f"--output_dir={out}",
            "--total_steps=7200",
            "--eval_episodes=4",
            "--stop_success_rate=1.01",
            "--checkpoint_every=1",
        ],
        cwd=tmp_path,
    )
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == 7200 and summary["reward"] == "shaped" and summary["frames_encoded"] > 16
    assert summary["stopped_by"] == "steps" and summary["torch_threads"] == 1
    assert summary["reward_precision"] == "fp32"  # the default, on every CPU
    assert json.loads(proc.stdout.strip().splitlines()[-1])["task"] == "PushDrawer"
    assert not list(scratch.glob("SB3-*")), "stable-baselines3's default logger left its folders"
    history = json.loads((out / "history.json").read_text())
    assert [row["iteration"] for row in history] == list(range(1, 7))  # resumed, not restarted
    assert [row.get("eval_success_rate") for row in history][1:] == [None] * 5
    assert history[0]["success_rate"] == 0.0 and summary["eval_successes"] >= 2, (history, summary)
    for name in (
        "policy.zip",
        "vecnormalize.pkl",
        "reward_curve.png",
        "grasps.png",
        "goal.png",
        "history.json",
        "rollout.mp4",
    ):
        assert (out / name).is_file(), name
    trajectory = ProxyTrajectory.load(out / "proxy_trajectory.npz")
    assert trajectory.success and trajectory.seed == summary["trajectory"]["seed"]
    goal = (out / "goal.png").read_bytes()
    for change, named in (({"task": "CloseCabinet"}, "'task'"), ({"ppo": PPOSettings(n_envs=4)}, "'ppo'")):
        with pytest.raises(
            ValueError, match=f"--resume: .*checkpoint is a run with .*this one changes \\[{named}"
        ):
            train_proxy(TrainProxyConfig(**{**common, "total_steps": 20000, **change}))
    assert (out / "goal.png").read_bytes() == goal  # refused before anything was overwritten
    # A checkpoint from before out_of_bounds and reach_shaping were recorded scored every frame by its image.
    identity_file = out / CHECKPOINT / RUN_IDENTITY
    legacy = {k: v for k, v in json.loads(identity_file.read_text()).items() if k not in LEGACY_IDENTITY}
    identity_file.write_text(json.dumps(legacy))
    with pytest.raises(ValueError, match=r"this one changes \['out_of_bounds'\]"):
        check_resumable(out / CHECKPOINT, TrainProxyConfig(**common).run_identity())
    legacy_identity = TrainProxyConfig(**common, out_of_bounds="image").run_identity()
    check_resumable(out / CHECKPOINT, legacy_identity)
    # A proxy setting added since (carry_gravcomp): the older run ran its default, and only that resumes.
    legacy["proxy"] = {k: v for k, v in legacy["proxy"].items() if k != "carry_gravcomp"}
    identity_file.write_text(json.dumps(legacy))
    check_resumable(out / CHECKPOINT, legacy_identity)
    with pytest.raises(ValueError, match=r"this one changes \['proxy'\]"):
        check_resumable(
            out / CHECKPOINT,
            TrainProxyConfig(
                **common, out_of_bounds="image", proxy=ProxySettings(carry_gravcomp=0.5)
            ).run_identity(),
        )
    # The encoder is named by its weights' hash, so a run moved to another checkout or virtual environment
    # resumes; a checkpoint that recorded the folder is fingerprinted where the folder still loads.
    weights = json.loads((default_encoder_dir() / "provenance.json").read_text())["sha256"][
        "model.safetensors"
    ]
    assert legacy_identity["encoder"] == f"sha256:{weights}"
    identity_file.write_text(json.dumps(legacy | {"encoder": str(default_encoder_dir())}))
    check_resumable(out / CHECKPOINT, legacy_identity)
    identity_file.write_text(json.dumps(legacy | {"encoder": str(tmp_path / "gone")}))
    with pytest.raises(ValueError, match=r"this one changes \['encoder'\]"):
        check_resumable(out / CHECKPOINT, legacy_identity)
    with pytest.raises(ValueError, match="checkpoint_every=0: expected >= 1"):
        TrainProxyConfig(**{**common, "checkpoint_every": 0})
    with pytest.raises(ValueError, match=r"confirm_success_rate=0: expected in \(0, 1\]"):
        TrainProxyConfig(**{**common, "confirm_success_rate": 0})


def test_one_lucky_iteration_does_not_stop_training(tmp_path):
    """The stop rule on a constructed history: a spike of the training success is checked by the
    deterministic evaluation, and training stops only when that confirms it."""
    cfg = TrainProxyConfig(reward="oracle", output_dir=tmp_path)  # 95 % triggers a check, 80 % confirms
    history = []
    progress = TrainingProgress(cfg, tmp_path, time.perf_counter(), history, identity={})

    def iteration(success_rate):
        row = {"iteration": len(history) + 1, "steps": 1200 * (len(history) + 1), "wall_s": 1.0}
        history.append(row | {"episodes": 16, "mean_return": 0.0, "success_rate": success_rate})

    iteration(0.5)
    assert not progress.wants_check() and progress.stop_reason() is None
    iteration(1.0)  # the spike
    assert progress.wants_check() and progress.stop_reason() is None
    progress.record_check(0.1)  # the deterministic policy does not have the skill
    assert progress.stop_reason() is None
    for _ in range(CONFIRM_GAP - 1):
        iteration(1.0)
        assert not progress.wants_check()  # too soon after the failed check
    iteration(0.9)
    assert not progress.wants_check()
    iteration(1.0)
    assert progress.wants_check()
    progress.record_check(0.8)
    assert progress.stop_reason() == "success"
    progress.bar.close()


def test_a_run_still_learning_at_its_step_budget_goes_on_to_the_longer_one(tmp_path):
    """PullTray's runs were at 69-81 % training success when 54,000 steps stopped them: a training success in
    the last ``LEARNING_WINDOW`` iterations buys up to ``learning_factor`` times the budget; a run that
    learned nothing stops.
    """
    cfg = TrainProxyConfig(reward="oracle", output_dir=tmp_path, total_steps=6000, learning_factor=4.0)

    def stop(success_rates: list[float]) -> tuple[int, str]:
        history = []
        progress = TrainingProgress(cfg, tmp_path, time.perf_counter(), history, identity={})
        for k, success_rate in enumerate(success_rates, start=1):
            row = {"iteration": k, "steps": 1200 * k, "wall_s": 1.0, "episodes": 16, "mean_return": 0.0}
            history.append(row | {"success_rate": success_rate, "reach_rate": 1.0})
            reason = progress.stop_reason(1200 * k)
            if reason is not None:
                progress.bar.close()
                return 1200 * k, reason
        raise AssertionError("never stopped")

    assert stop([0.0] * 30) == (6000, "steps")  # nothing learned: the step budget
    # A success at iteration 4 keeps it going until it leaves the window.
    assert stop([0, 0, 0, 0.25] + [0.0] * 26) == (1200 * (4 + LEARNING_WINDOW), "steps")
    assert stop([0, 0, 0, 0.25] + [0.5] * 26) == (24000, "steps")  # still learning: the longer budget ends it


def test_the_deterministic_policy_is_checked_every_few_iterations_once_anything_succeeded(tmp_path):
    """MoveBasket's deterministic policy evaluated 100 % while its training iterations (a stochastic policy)
    succeeded 19 %: checks come every ``check_every`` iterations after the first training success too."""
    cfg = TrainProxyConfig(reward="oracle", output_dir=tmp_path, check_every=4)
    history = []
    progress = TrainingProgress(cfg, tmp_path, time.perf_counter(), history, identity={})

    def iteration(success_rate):
        row = {"iteration": len(history) + 1, "steps": 1200 * (len(history) + 1), "wall_s": 1.0}
        history.append(row | {"episodes": 16, "mean_return": 0.0, "success_rate": success_rate})
        return progress.wants_check()

    assert not any(iteration(0.0) for _ in range(6))  # nothing succeeded yet: no evaluation to waste
    assert [iteration(r) for r in (0.0625, 0.0, 0.125, 0.0, 0.1875)] == [False] * 4 + [True]  # 4 after 7
    progress.record_check(0.5)
    assert progress.stop_reason() is None
    assert [iteration(0.25) for _ in range(4)] == [False, False, False, True]
    progress.record_check(1.0)
    assert progress.stop_reason() == "success"
    progress.bar.close()
    never = TrainingProgress(
        TrainProxyConfig(reward="oracle", output_dir=tmp_path, check_every=0), tmp_path, 0.0, history, {}
    )
    assert not never.wants_check()  # 0: only a training success at stop_success_rate calls a check
    never.bar.close()
    with pytest.raises(ValueError, match="check_every=-1: expected >= 0"):
        TrainProxyConfig(reward="oracle", check_every=-1)
