"""The model env's settings: H, lambda, the clip of U, member choice, termination, clipping."""

from __future__ import annotations

from dataclasses import dataclass

from torchrl_maple.configs.base import SectionConfig
from torchrl_maple.configs.run import check_bool
from torchrl_maple.errors import UnknownNameError
from torchrl_maple.ranges import number_in, one_of, positive_int

__all__ = ["ModelEnvConfig"]


@dataclass
class ModelEnvConfig(SectionConfig):
    """The imagined rollouts of MAPLE and MOPO (``recipes/config/algo``): the model env owns
    lambda, the clip of the uncertainty U, the choice of member and the termination rule; the
    rollout length H; and the two clips the authors' code derives from lambda and the data's
    rewards (``q_target_clip``: the critics' TD targets, ``reward_clip``: each imagined
    penalized reward). ``instantiate(cfg, world_model=..., dataset=..., batch_size=...)``
    builds the env (:func:`~torchrl_maple.envs.make_model_env`)."""

    horizon: int = 10
    """H: rollout and segment length."""
    penalty_coef: float | None = 0.25
    """lambda of the penalized reward ``r - lambda * U``."""
    penalty_clip: float | None = 40.0
    """U clipped to ``[0, penalty_clip]`` (``None``: no clip)."""
    penalty_over: str = "all"
    """U's max over ``all`` members (TF) or the ``elites`` (PT)."""
    member_choice: str = "trajectory"
    """One member per imagined trajectory (Alg. 1); ``step``: TF's per-step choice."""
    termination: str | None = None
    """``None``: the env family's rule."""
    q_target_clip: bool = True
    """TD targets to ``[min r - lambda * clip, max r] / (1 - gamma)``."""
    reward_clip: bool = True
    """Each imagined ``r - lambda * U`` to ``[min r - lambda * clip, max r]``."""

    _target_: str = "torchrl_maple.configs.builders._make_model_env"

    section = "algo"

    def check(self) -> None:
        positive_int(self.key("horizon"), self.horizon)
        number_in(self.key("penalty_coef"), self.penalty_coef, 0.0, optional=True)
        number_in(self.key("penalty_clip"), self.penalty_clip, 0.0, optional=True)
        one_of(self.key("penalty_over"), self.penalty_over, ("all", "elites"))
        one_of(self.key("member_choice"), self.member_choice, ("trajectory", "step"))
        if self.termination:
            self.check_termination(None)
        for name in ("q_target_clip", "reward_clip"):
            check_bool(self.key(name), getattr(self, name))

    def check_termination(self, env_id: str | None) -> str | None:
        """The termination rule (``termination``, else ``env_id``'s family) is known; returns
        it (``None``: neither is set)."""
        from torchrl_maple.envs import get_termination

        rule = self.termination or env_id
        if rule is None:
            return None
        try:
            get_termination(rule)
        except (KeyError, ValueError) as err:
            key = self.key("termination") if self.termination else "env_id"
            raise UnknownNameError(
                key,
                rule,
                str(err).strip("'\""),
                f"set {self.key('termination')} to a known rule (e.g. none)",
            ) from None
        return rule
