"""Changed-dynamics MuJoCo envs (paper Table 5): fields scaled exactly, physics changed."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from torchrl_maple.envs.perturb import (
    PerturbationError,
    PerturbedGymEnv,
    make_perturbed_env,
    parse_perturbation,
    perturbation_name,
    perturbed_env_factory,
    register_perturbed_env,
)

FIELDS = {
    "gravity": ["opt.gravity"],
    "mass": ["body_mass", "body_inertia"],
    "friction": ["geom_friction"],
    "gear": ["actuator_gear"],
    "damping": ["dof_damping"],
    "viscosity": ["opt.viscosity"],
    "fluid_density": ["opt.density"],
}
OTHERS = [
    "opt.gravity",
    "opt.viscosity",
    "opt.density",
    "opt.timestep",
    "body_mass",
    "body_inertia",
    "body_pos",
    "geom_friction",
    "geom_size",
    "dof_damping",
    "dof_armature",
    "actuator_gear",
    "jnt_stiffness",
]


def _field(model, name: str) -> np.ndarray:
    obj = model
    for part in name.split("."):
        obj = getattr(obj, part)
    return np.array(obj, dtype=np.float64)


def _model(env_id: str, perturb=None):
    env = make_perturbed_env(env_id, perturb)
    return env, env.unwrapped.model


@pytest.mark.parametrize("env_id", ["Hopper-v5", "HalfCheetah-v5", "Walker2d-v5"])
@pytest.mark.parametrize(
    "name,factor",
    [("gravity", 0.5), ("mass", 1.5), ("friction", 0.5), ("gear", 0.5), ("damping", 2.0)],
)
def test_exactly_the_named_fields_scale(env_id, name, factor):
    base_env, base = _model(env_id)
    env, model = _model(env_id, f"{name}:{factor}")
    for field in OTHERS:
        expected = _field(base, field) * (factor if field in FIELDS[name] else 1.0)
        np.testing.assert_allclose(_field(model, field), expected, rtol=1e-12, err_msg=field)
    assert env.unwrapped.perturbation == {name: factor}
    env.close()
    base_env.close()


def test_perturbations_compose():
    base_env, base = _model("Hopper-v5")
    env, model = _model("Hopper-v5", "[gravity:0.5,friction:1.5]")
    np.testing.assert_allclose(model.opt.gravity, base.opt.gravity * 0.5)
    np.testing.assert_allclose(model.geom_friction, base.geom_friction * 1.5)
    np.testing.assert_allclose(model.body_mass, base.body_mass)
    env.close()
    base_env.close()


def _fall_velocity(model, steps: int = 50) -> float:
    """Vertical velocity of the Hopper's torso after ``steps`` physics steps in the air."""
    data = mujoco.MjData(model)
    data.qpos[1] = 2.0  # rootz: far above the floor, no contact for 0.1 s
    for _ in range(steps):
        mujoco.mj_step(model, data)
    assert data.ncon == 0
    return float(data.qvel[1])


@pytest.mark.parametrize("factor", [0.5, 1.5])
def test_gravity_scales_free_fall(factor):
    base_env, base = _model("Hopper-v5")
    env, model = _model("Hopper-v5", f"gravity:{factor}")
    v0, v = _fall_velocity(base), _fall_velocity(model)
    assert v0 == pytest.approx(-9.81 * 50 * base.opt.timestep, rel=0.05)
    assert v == pytest.approx(factor * v0, rel=1e-6)
    env.close()
    base_env.close()


def test_mass_scales_the_inertia_matrix():
    """M(q) = (bodies' part) + armature: the bodies' part scales by the factor."""
    base_env, base = _model("Walker2d-v5")
    env, model = _model("Walker2d-v5", "mass:1.5")
    mats = []
    for m in (base, model):
        data = mujoco.MjData(m)
        data.qpos[:] = base_env.unwrapped.init_qpos + 0.1
        mujoco.mj_forward(m, data)
        full = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, data, full)
        mats.append(full - np.diag(m.dof_armature))
    np.testing.assert_allclose(mats[1], 1.5 * mats[0], rtol=1e-9, atol=1e-12)
    env.close()
    base_env.close()


def _forces(model, qvel: float, ctrl: float) -> tuple[np.ndarray, np.ndarray]:
    """Reacher's joint forces at rest pose: the motors' ``gear * ctrl`` and the joints'
    passive ``-damping * qvel`` (Reacher has no springs)."""
    data = mujoco.MjData(model)
    data.qvel[:2] = qvel
    data.ctrl[:] = ctrl
    mujoco.mj_forward(model, data)
    return data.qfrc_actuator[:2].copy(), data.qfrc_passive[:2].copy()


@pytest.mark.parametrize("factor", [0.5, 3.0])
def test_gear_and_damping_scale_the_joint_forces(factor):
    """By hand: Reacher's motors have gear 200 and its joints damping 1, so a control of 0.3
    gives 60 N m, and a joint speed of 2 rad/s a passive -2 N m; the kinds scale exactly these."""
    base_env, base = _model("Reacher-v5")
    actuator, passive = _forces(base, 2.0, 0.3)
    np.testing.assert_allclose(actuator, [60.0, 60.0], rtol=1e-9)
    np.testing.assert_allclose(passive, [-2.0, -2.0], rtol=1e-9)
    gear_env, geared = _model("Reacher-v5", f"gear:{factor}")
    damp_env, damped = _model("Reacher-v5", f"damping:{factor}")
    np.testing.assert_allclose(_forces(geared, 2.0, 0.3)[0], factor * actuator, rtol=1e-9)
    np.testing.assert_allclose(_forces(geared, 2.0, 0.3)[1], passive, rtol=1e-9)
    np.testing.assert_allclose(_forces(damped, 2.0, 0.3)[1], factor * passive, rtol=1e-9)
    np.testing.assert_allclose(_forces(damped, 2.0, 0.3)[0], actuator, rtol=1e-9)
    for env in (base_env, gear_env, damp_env):
        env.close()


@pytest.mark.parametrize("factor", [0.5, 4.0])
def test_gear_scales_the_mountain_cars_engine(factor):
    """By hand (gymnasium's Continuous_MountainCar): ``v' = v + a * power - 0.0025 cos(3 x)``
    with power 0.0015; gear:F makes the engine's part F times larger."""
    env = make_perturbed_env("MountainCarContinuous-v0", f"gear:{factor}")
    env.reset(seed=0)
    env.unwrapped.state = np.array([-0.5, 0.0])
    (x, v), *_ = env.step(np.array([0.8], dtype=np.float32))
    assert v == pytest.approx(0.8 * 0.0015 * factor - 0.0025 * np.cos(3 * -0.5), rel=1e-6)
    assert x == pytest.approx(-0.5 + v, rel=1e-6)
    env.close()
    with pytest.raises(PerturbationError, match="'gear'.*Pendulum-v1"):
        make_perturbed_env("Pendulum-v1", "gear:0.5")


def _fluid_force(model) -> np.ndarray:
    """Swimmer's fluid force on its five dofs for one fixed moving state."""
    data = mujoco.MjData(model)
    data.qpos[2:] = [0.3, -0.4, 0.5]
    data.qvel[:] = [0.7, -0.2, 0.9, -1.1, 1.3]
    mujoco.mj_forward(model, data)
    return data.qfrc_fluid.copy()


@pytest.mark.parametrize("visc,dens", [(2.0, 1.0), (1.0, 0.25), (3.0, 0.5)])
def test_fluid_kinds_scale_the_stokes_and_the_quadratic_drag(visc, dens):
    """By hand: MuJoCo's fluid force is Stokes drag, linear in the viscosity, plus quadratic
    drag, linear in the density. So with ``A`` the force of the viscosity alone (density 0) and
    ``B`` that of the density alone, the changed fluid gives ``visc * A + dens * B``."""
    env, base = _model("Swimmer-v5")
    assert (float(base.opt.viscosity), float(base.opt.density)) == (0.1, 4000.0)
    only_viscous = mujoco.MjModel.from_xml_path(env.unwrapped.fullpath)
    only_viscous.opt.density = 0.0
    only_quadratic = mujoco.MjModel.from_xml_path(env.unwrapped.fullpath)
    only_quadratic.opt.viscosity = 0.0
    viscous, quadratic = _fluid_force(only_viscous), _fluid_force(only_quadratic)
    assert np.abs(viscous).max() > 1e-3 and np.abs(quadratic).max() > 1e-3
    np.testing.assert_allclose(_fluid_force(base), viscous + quadratic, rtol=1e-9, atol=1e-12)
    changed_env, changed = _model("Swimmer-v5", f"viscosity:{visc},fluid_density:{dens}")
    np.testing.assert_allclose(
        _fluid_force(changed), visc * viscous + dens * quadratic, rtol=1e-9, atol=1e-12
    )
    env.close()
    changed_env.close()


@pytest.mark.parametrize(
    "env_id,spec,field",
    [
        ("Swimmer-v5", "damping:2", "dof_damping"),
        ("Hopper-v5", "viscosity:2", "opt.viscosity"),
        ("Walker2d-v5", "fluid_density:0.5", "opt.density"),
    ],
)
def test_a_kind_that_cannot_act_is_refused(env_id, spec, field):
    with pytest.raises(PerturbationError, match=rf"{env_id}.*{field} is zero.*non-zero"):
        make_perturbed_env(env_id, spec)


def _rollout_obs(env, steps: int = 60) -> np.ndarray:
    obs, _ = env.reset(seed=0)
    out = [obs]
    for t in range(steps):
        obs, *_ = env.step(np.full(env.action_space.shape, 0.5 * np.sin(0.3 * t)))
        out.append(obs)
    return np.stack(out)


@pytest.mark.parametrize(
    "spec", ["mass:1.5", "friction:0.5", "gravity:0.5", "gear:0.5", "damping:2"]
)
def test_perturbation_changes_the_physics(spec):
    base = _rollout_obs(make_perturbed_env("Hopper-v5"))
    changed = _rollout_obs(make_perturbed_env("Hopper-v5", spec))
    np.testing.assert_array_equal(base[0], changed[0])  # same reset
    assert np.abs(base[-1] - changed[-1]).max() > 1e-2


def test_friction_slows_a_sliding_body():
    """The HalfCheetah pushed along the floor: more friction, less distance."""
    dist = {}
    for factor in (0.5, 1.0, 1.5):
        env = make_perturbed_env("HalfCheetah-v5", f"friction:{factor}")
        env.reset(seed=0)
        data = env.unwrapped.data
        data.qvel[0] = 3.0  # rootx velocity
        x0 = float(data.qpos[0])
        for _ in range(40):
            env.step(np.zeros(6))
        dist[factor] = float(env.unwrapped.data.qpos[0]) - x0
        env.close()
    assert dist[0.5] > dist[1.0] > dist[1.5]


def test_registered_id_factory_and_torchrl_env():
    gym_id = register_perturbed_env("hopper-medium-v2", "friction:0.5")
    assert gym_id == "torchrl_maple/Hopper-friction0.5-v5"
    assert register_perturbed_env("Hopper-v5", None) == "Hopper-v5"
    env = gym.make(gym_id)
    assert env.spec.max_episode_steps == 1000
    assert float(env.unwrapped.model.geom_friction[0, 0]) == pytest.approx(0.5)
    env.close()
    vec = gym.make_vec(gym_id, num_envs=2, vectorization_mode="sync")
    assert float(vec.envs[1].unwrapped.model.geom_friction[0, 0]) == pytest.approx(0.5)
    vec.close()
    made = perturbed_env_factory("Walker2d-v5", "gravity:1.5")()
    assert made.unwrapped.model.opt.gravity[2] == pytest.approx(-9.81 * 1.5)
    made.close()
    tenv = PerturbedGymEnv("HalfCheetah-v5", perturb="mass:0.5")
    assert tenv.rollout(3)["next", "reward"].shape == (3, 1)
    assert tenv._env.unwrapped.perturbation == {"mass": 0.5}
    tenv.close()


@pytest.mark.parametrize(
    "spec,match",
    [
        ("density:0.5", r"unknown field 'density' \(the paper's 'density' is 'mass' here\)"),
        ("gravity:0", r"must be in \[0.01, 100.0\]"),
        ("gravity:-1.5", r"must be in \[0.01, 100.0\]"),
        ("gravity:inf", r"must be in \[0.01, 100.0\]"),
        ("gravity", "is not 'field:factor'"),
        ("gravity:x", "not a number"),
        ("gravity:0.5,gravity:2", "given twice"),
        (3, "not a spec"),
    ],
)
def test_bad_specs_raise_before_any_env(spec, match):
    with pytest.raises(PerturbationError, match=match):
        parse_perturbation(spec)
    with pytest.raises(PerturbationError, match=match):
        perturbed_env_factory("Hopper-v5", spec)


def test_non_mujoco_env_is_refused():
    with pytest.raises(PerturbationError, match="no MuJoCo model"):
        make_perturbed_env("CartPole-v1", "gravity:0.5")


def test_names():
    assert parse_perturbation(None) == parse_perturbation("none") == parse_perturbation([]) == {}
    assert perturbation_name(["gravity:0.5", "friction:1.5"]) == "gravity0.5_friction1.5"
    assert perturbation_name(None) == "original"


def test_the_evaluation_path_deploys_in_the_perturbed_env():
    """The perturbed factory feeds the package's one evaluation path (and the hook's factory)."""
    import torch

    from torchrl_maple.evaluation import evaluate, gym_env_factory, make_eval_env
    from torchrl_maple.modules import make_actor

    torch.manual_seed(0)
    actor = make_actor(11, 3, context_dim=None, hidden=(8,))
    returns = {}
    for spec in (None, "friction:0.5"):
        env = make_eval_env(perturbed_env_factory("Hopper-v5", spec)(), prev_action=False)
        returns[spec] = evaluate(actor, env, 1, seed=0, max_steps=30, env_id="Hopper-v5")["return"]
        env.close()
    assert returns[None] != returns["friction:0.5"]
    batched = gym_env_factory(register_perturbed_env("Hopper-v5", "friction:0.5"), num_envs=2)
    out = evaluate(actor, make_eval_env(batched(), prev_action=False), 2, seed=0, max_steps=30)
    assert out["returns"][0] == pytest.approx(returns["friction:0.5"], rel=1e-6)  # same seed
