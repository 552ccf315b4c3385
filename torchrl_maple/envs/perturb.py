"""Changed-dynamics MuJoCo envs for the deployment test of paper Sec. 6.4 (Table 5).

MAPLE claims that its adaptable policy survives dynamics the offline data never saw. The paper
tests this by scaling a physical parameter of the original env by 50 % up or down: the density of
Walker2d, the gravity of HalfCheetah, the friction of Hopper. Here a *perturbation* is a list of
``field:factor`` terms applied to the MuJoCo model of a gymnasium env right after it is made:

* ``gravity:F`` -- ``model.opt.gravity *= F``;
* ``mass:F`` -- the paper's "density": every ``model.body_mass`` *and* ``model.body_inertia``
  scaled by ``F`` together (the same shapes made of a denser material); MuJoCo's derived
  constants (subtree masses, inverse weights) are recomputed with ``mj_setConst``;
* ``friction:F`` -- every ``model.geom_friction`` (sliding, torsional, rolling) scaled by ``F``;
  MuJoCo combines two geoms' friction with a max, so every contact's friction scales by ``F``;
* ``gear:F`` -- every ``model.actuator_gear`` scaled by ``F``: the motors' strength (the same
  control gives ``F`` times the force or torque);
* ``damping:F`` -- every ``model.dof_damping`` (the joints' viscous damping) scaled by ``F``;
* ``viscosity:F`` and ``fluid_density:F`` -- the medium's ``model.opt.viscosity`` and
  ``model.opt.density``: MuJoCo's fluid forces (Swimmer-v5 swims through a fluid of density 4000
  and viscosity 0.1), whose Stokes drag is linear in the viscosity and whose quadratic drag is
  linear in the density.

A kind whose fields are all zero in an env (``damping`` on Swimmer-v5, ``viscosity`` on Hopper-v5)
would change nothing, so it is refused with an error naming the field.

Classic control has no MuJoCo model: there ``gravity:F`` scales Pendulum-v1's ``g``, ``mass:F``
its ``m``, and ``gear:F`` MountainCarContinuous-v0's ``power`` (:data:`CLASSIC_FIELDS`).

Specs compose: ``"gravity:0.5,friction:1.5"``, ``["gravity:0.5", "friction:1.5"]`` or
``{"gravity": 0.5}``. The same spec gives a gymnasium env (:func:`make_perturbed_env`), a
picklable factory (:func:`perturbed_env_factory`), a registered gymnasium id usable wherever an
env id is (:func:`register_perturbed_env`) and a TorchRL env (:class:`PerturbedGymEnv`).
"""

from __future__ import annotations

import functools
import math
import re
from collections.abc import Callable, Iterable, Mapping

import numpy as np
from torchrl.envs.libs.gym import GymEnv

from torchrl_maple.errors import ConfigError, MapleError

PERTURB_FIELDS: dict[str, tuple[str, ...]] = {
    "gravity": ("opt.gravity",),
    "mass": ("body_mass", "body_inertia"),
    "friction": ("geom_friction",),
    "gear": ("actuator_gear",),
    "damping": ("dof_damping",),
    "viscosity": ("opt.viscosity",),
    "fluid_density": ("opt.density",),
}
"""perturbation name -> the MuJoCo model fields it scales."""

CLASSIC_FIELDS: dict[str, str] = {"gravity": "g", "mass": "m", "gear": "power"}
"""perturbation name -> the attribute it scales in a classic-control env: Pendulum-v1's ``g``
and ``m``, MountainCarContinuous-v0's ``power`` (the engine's strength, ``dv = a * power``
against a fixed ``0.0025 cos(3 x)``)."""

CLAIMS_CPU_WORLDS: dict[str, dict[str, str]] = {
    "InvertedDoublePendulum-v5": {"harder": "gravity:2", "easier": "gravity:0.5"},
    "Pendulum-v1": {"harder": "mass:1.5", "easier": "mass:0.5"},
    "Swimmer-v5": {"harder": "fluid_density:0.5", "easier": "gear:3"},
}
"""The changed worlds of the CPU-scale claims suite, chosen before any result of its methods:
the poles of InvertedDoublePendulum fall faster (gravity x 2) or slower (x 0.5); Pendulum's
torque moves a heavier (mass x 1.5: ``3 u / (m l^2)``) or lighter (x 0.5) rod against the same
gravity; Swimmer swims through a fluid half as dense (its thrust is the fluid's drag) or with
motors three times as strong. IDP's are a second choice, made by a rule written down before its
candidates were measured on the behaviour snapshots (a first choice, gravity x 1.5, did not
move the behaviour policy's return); Swimmer's were picked by the suite's last-round rule from
24 measured candidates (docs/results/claims_cpu/README.md)."""

FACTOR_RANGE = (0.01, 100.0)
"""Allowed factors: the paper scales by 0.5 and 1.5; beyond x100 (or below x0.01) MuJoCo's
integrator diverges within a few steps, and the env's name stays a valid gymnasium id."""

_TERM = re.compile(r"^\s*([A-Za-z_]+)\s*[:=]\s*([^\s,]+)\s*$")


class PerturbationError(MapleError, ValueError):
    """A perturbation spec that cannot be applied (unknown field, bad factor, malformed)."""


def _bad(spec, why: str) -> PerturbationError:
    known = ", ".join(PERTURB_FIELDS)
    return PerturbationError(
        f"bad perturbation {spec!r}: {why}; write terms 'field:factor' with field in ({known}) "
        f"and a factor in [{FACTOR_RANGE[0]}, {FACTOR_RANGE[1]}], e.g. 'gravity:0.5' or "
        "'[mass:1.5,friction:0.5]'"
    )


def _factor(spec, name: str, value) -> float:
    try:
        factor = float(value)
    except (TypeError, ValueError):
        raise _bad(spec, f"the factor of {name!r} is {value!r}, not a number") from None
    low, high = FACTOR_RANGE
    if not math.isfinite(factor) or not low <= factor <= high:
        raise _bad(spec, f"the factor of {name!r} must be in [{low}, {high}], got {value!r}")
    return factor


def _terms(spec) -> list:
    if isinstance(spec, Mapping):
        return list(spec.items())
    if isinstance(spec, str):
        text = spec.strip().strip("[]").strip()
        return [t for t in text.split(",") if t.strip()] if text else []
    if isinstance(spec, Iterable):
        return [t for item in spec for t in _terms(item)]
    raise _bad(spec, f"a {type(spec).__name__} is not a spec")


def parse_perturbation(spec) -> dict[str, float]:
    """``"gravity:0.5,friction:1.5"`` (or a list or dict of such terms) -> ``{field: factor}``.

    ``None``, ``""``, ``"none"`` and ``[]`` mean no change (``{}``). A field named twice, an
    unknown field, a malformed term or a non-positive factor raise :class:`PerturbationError`.

    Examples:
        >>> parse_perturbation("[gravity:0.5, friction:1.5]")
        {'gravity': 0.5, 'friction': 1.5}
        >>> parse_perturbation({"mass": 2})
        {'mass': 2.0}
    """
    if spec is None or (isinstance(spec, str) and spec.strip().lower() in ("", "none", "null")):
        return {}
    out: dict[str, float] = {}
    for term in _terms(spec):
        if isinstance(term, tuple):
            name, value = term
        else:
            match = _TERM.match(str(term))
            if match is None:
                raise _bad(spec, f"the term {term!r} is not 'field:factor'")
            name, value = match.groups()
        name = str(name).strip().lower()
        if name not in PERTURB_FIELDS:
            hint = (
                " (the paper's 'density' is 'mass' here) and a fluid's density 'fluid_density'"
                if name == "density"
                else ""
            )
            raise _bad(spec, f"unknown field {name!r}{hint}")
        if name in out:
            raise _bad(spec, f"{name!r} is given twice")
        out[name] = _factor(spec, name, value)
    return out


def check_perturbation(key: str, value) -> None:
    """A changed-dynamics spec of a config (``gravity:0.5``, ``[mass:1.5,friction:0.5]``) that
    parses; else a :class:`~torchrl_maple.errors.ConfigError` naming ``key`` and the fields."""
    try:
        parse_perturbation(value)
    except PerturbationError as err:
        why = str(err).split(": ", 1)[-1].split("; write terms")[0]
        raise ConfigError(
            key,
            value,
            why,
            f"write {key}=field:factor with field in ({', '.join(PERTURB_FIELDS)}) and a factor "
            f"in [{FACTOR_RANGE[0]}, {FACTOR_RANGE[1]}], "
            f"e.g. {key}=gravity:0.5 or {key}=[mass:1.5,friction:0.5]",
        ) from None


def _exact(value: float) -> str:
    """The shortest text of ``value`` that reads back as the same float: ``%g`` where that is
    exact (``2``, ``0.5``), else ``repr`` (``0.5000001``); inside :data:`FACTOR_RANGE` neither
    has an exponent, so the text is a valid part of a gymnasium id and of a file name."""
    short = f"{value:g}"
    return short if float(short) == value else repr(float(value))


def perturbation_name(spec) -> str:
    """A file-name-safe name of a spec, exact in its factors: ``"gravity0.5_friction1.5"``,
    ``"gravity0.5000001"`` (two specs have one name only if their factors are equal), or
    ``"original"``."""
    terms = parse_perturbation(spec)
    return "_".join(f"{k}{_exact(v)}" for k, v in terms.items()) or "original"


def apply_perturbation(model, spec, data=None) -> dict[str, float]:
    """Scale the fields of a ``mujoco.MjModel`` in place; returns the parsed spec.

    ``data`` (the env's ``MjData``) is needed for ``mass``: MuJoCo's derived constants are
    recomputed with ``mujoco.mj_setConst(model, data)``.
    """
    terms = parse_perturbation(spec)
    _check_acts(model, terms)
    if "gravity" in terms:
        model.opt.gravity[:] = np.asarray(model.opt.gravity) * terms["gravity"]
    if "mass" in terms:
        import mujoco

        model.body_mass[:] = model.body_mass * terms["mass"]
        model.body_inertia[:] = model.body_inertia * terms["mass"]
        if data is None:
            data = mujoco.MjData(model)
        mujoco.mj_setConst(model, data)
    if "friction" in terms:
        model.geom_friction[:] = model.geom_friction * terms["friction"]
    if "gear" in terms:
        model.actuator_gear[:] = model.actuator_gear * terms["gear"]
    if "damping" in terms:
        model.dof_damping[:] = model.dof_damping * terms["damping"]
    if "viscosity" in terms:
        model.opt.viscosity = float(model.opt.viscosity) * terms["viscosity"]
    if "fluid_density" in terms:
        model.opt.density = float(model.opt.density) * terms["fluid_density"]
    return terms


def _model_field(model, path: str) -> np.ndarray:
    value = model
    for part in path.split("."):
        value = getattr(value, part)
    return np.asarray(value, dtype=float)


def _check_acts(model, terms: dict[str, float]) -> None:
    """Refuse a kind whose every field is zero in this model: scaling it would change nothing."""
    for name in terms:
        fields = PERTURB_FIELDS[name]
        if all(not np.any(_model_field(model, f)) for f in fields):
            raise PerturbationError(
                f"{name}:{terms[name]:g} cannot change this env: its {' and '.join(fields)} "
                f"{'is' if len(fields) == 1 else 'are'} zero, so any factor leaves the dynamics "
                "as they are; choose a kind whose field is non-zero here"
            )


def _mujoco_parts(env, env_id: str):
    base = env.unwrapped
    model, data = getattr(base, "model", None), getattr(base, "data", None)
    if model is None or not hasattr(model, "opt"):
        env.close()
        raise PerturbationError(
            f"env {env_id!r} has no MuJoCo model (env.unwrapped.model): perturbations apply "
            "only to MuJoCo envs such as 'Hopper-v5'"
        )
    return model, data


def make_perturbed_env(env_id: str, perturb=None, **make_kwargs):
    """``gymnasium.make(env_id, **make_kwargs)`` with its MuJoCo model perturbed by ``perturb``.

    The spec is checked before the env is made. The env carries the parsed spec as
    ``env.unwrapped.perturbation``.

    Examples:
        >>> env = make_perturbed_env("Hopper-v5", "friction:0.5")
        >>> float(env.unwrapped.model.geom_friction[0, 0])
        0.5
        >>> env.close()
    """
    import gymnasium as gym

    from torchrl_maple.data import resolve_gym_id

    terms = parse_perturbation(perturb)
    env = gym.make(resolve_gym_id(env_id), **make_kwargs)
    _perturb(env, env_id, terms)
    return env


def _perturb(env, env_id: str, terms: dict[str, float]) -> None:
    if terms and _is_classic(env.unwrapped):
        _perturb_classic(env, env_id, terms)
    elif terms:  # an unperturbed env may be any env
        model, data = _mujoco_parts(env, env_id)
        try:
            apply_perturbation(model, terms, data)
        except PerturbationError as err:
            env.close()
            raise PerturbationError(f"env {env_id!r}: {err}") from None
    env.unwrapped.perturbation = terms


def _is_classic(base) -> bool:
    """No MuJoCo model, but one of :data:`CLASSIC_FIELDS`' attributes (Pendulum-v1)."""
    has_model = hasattr(getattr(base, "model", None), "opt")
    return not has_model and any(hasattr(base, attr) for attr in CLASSIC_FIELDS.values())


def _perturb_classic(env, env_id: str, terms: dict[str, float]) -> None:
    base = env.unwrapped
    for name, factor in terms.items():
        attr = CLASSIC_FIELDS.get(name)
        if attr is None or not hasattr(base, attr):
            env.close()
            raise PerturbationError(
                f"env {env_id!r} has no MuJoCo model and no {name!r} to scale: a classic-control "
                f"env takes only {sorted(CLASSIC_FIELDS)} through its attributes "
                f"{sorted(CLASSIC_FIELDS.values())} where it has them, e.g. 'gravity:1.5' on "
                "Pendulum-v1 or 'gear:0.5' on MountainCarContinuous-v0"
            )
        setattr(base, attr, float(getattr(base, attr)) * factor)


def perturbed_env_factory(env_id: str, perturb=None, **make_kwargs) -> Callable:
    """A picklable zero-argument factory of :func:`make_perturbed_env` (spec checked now)."""
    parse_perturbation(perturb)
    return functools.partial(make_perturbed_env, env_id, perturb, **make_kwargs)


def register_perturbed_env(env_id: str, perturb=None) -> str:
    """Register the perturbed env with gymnasium and return its id.

    The id is ``"torchrl_maple/<Env>-<name>-v<k>"`` (``torchrl_maple/Hopper-friction0.5-v5``;
    ``<name>`` is :func:`perturbation_name`, exact in every factor, so ``gravity:0.5000001``
    and ``gravity:0.5`` are two envs), so
    that code taking a gymnasium id (``gym.make_vec``, ``gym_env_factory``, ``GymEnv``) deploys
    in the changed dynamics, and the env family (for D4RL scores) is still ``hopper``. Without a
    perturbation the original id is returned.
    """
    import gymnasium as gym

    from torchrl_maple.data import resolve_gym_id

    terms = parse_perturbation(perturb)
    gym_id = resolve_gym_id(env_id)
    if not terms:
        return gym_id
    spec = gym.spec(gym_id)
    new_id = f"torchrl_maple/{spec.name}-{perturbation_name(terms)}-v{spec.version or 0}"
    kwargs = {"base_id": gym_id, "perturb": dict(terms)}
    known = gym.envs.registry.get(new_id)
    if known is None:
        gym.register(
            new_id,
            entry_point=_perturbed_entry,
            max_episode_steps=spec.max_episode_steps,
            kwargs=kwargs,
        )
    elif known.kwargs != kwargs:  # the exact names make this a programming error
        raise PerturbationError(
            f"env id {new_id!r} is registered with {known.kwargs}, not {kwargs}; register the "
            "perturbed env only through register_perturbed_env"
        )
    return new_id


def _perturbed_entry(base_id: str, perturb: dict, **kwargs):
    """gymnasium entry point: the base env (unwrapped of its TimeLimit) perturbed."""
    return make_perturbed_env(base_id, perturb, max_episode_steps=None, **kwargs).unwrapped


class PerturbedGymEnv(GymEnv):
    """TorchRL's :class:`~torchrl.envs.GymEnv` of a perturbed MuJoCo env.

    Examples:
        >>> env = PerturbedGymEnv("HalfCheetah-v5", perturb="gravity:1.5")
        >>> env.rollout(3)["next", "reward"].shape
        torch.Size([3, 1])
    """

    def __init__(self, env_name: str, perturb=None, **kwargs):
        self.perturbation = parse_perturbation(perturb)
        super().__init__(env_name, **kwargs)

    def _build_env(self, env_name: str, **kwargs):
        env = super()._build_env(env_name, **kwargs)
        _perturb(env, env_name, self.perturbation)
        return env
