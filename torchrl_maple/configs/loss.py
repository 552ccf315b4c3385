"""The sequence-SAC loss of MAPLE and MOPO: networks (``algo``) and the SAC terms (``trainer``)."""

from __future__ import annotations

from dataclasses import dataclass, field

from torchrl_maple.configs.base import SectionConfig
from torchrl_maple.configs.run import check_bool
from torchrl_maple.ranges import layer_widths, number_in, positive_int

__all__ = ["SequenceSACLossConfig"]


@dataclass
class SequenceSACLossConfig(SectionConfig):
    """:func:`~torchrl_maple.objectives.make_maple_loss`'s settings: MAPLE's two context
    extractors (``context=True``) or plain SAC (MOPO), the actor's log-std head, the discount
    and the entropy temperature. ``instantiate(cfg, obs_dim=..., act_dim=...,
    action_low=..., action_high=...)`` builds the loss."""

    context: bool = True
    """Both GRU context extractors (MAPLE); ``False``: plain SAC (MOPO)."""
    hidden_size: int | None = 128
    """GRU units of each extractor (with ``context``)."""
    context_dim: int | None = 16
    """Size of ``z`` (with ``context``)."""
    actor_hidden: list[int] = field(default_factory=lambda: [256, 256])
    critic_hidden: list[int] = field(default_factory=lambda: [256, 256])
    log_std_head: str | None = None
    """``None``: ``smooth``; ``clipped``: TF MAPLE's."""
    gamma: float = 0.99
    alpha_init: float = 1.0
    target_entropy: float | None = None
    """``None``: ``-action_dim``."""

    _target_: str = "torchrl_maple.configs.builders._make_loss"

    section = "algo"
    field_sections = {"gamma": "trainer", "alpha_init": "trainer", "target_entropy": "trainer"}

    def check(self) -> None:
        from torchrl_maple.modules.actor_critic import make_log_std_head

        check_bool(self.key("context"), self.context)
        if self.context:
            positive_int(self.key("hidden_size"), self.hidden_size)
            positive_int(self.key("context_dim"), self.context_dim)
        for name in ("actor_hidden", "critic_hidden"):
            layer_widths(self.key(name), getattr(self, name))
        number_in(self.key("gamma"), self.gamma, 0.0, 1.0, open_low=True)
        number_in(self.key("alpha_init"), self.alpha_init, 0.0, open_low=True)
        number_in(self.key("target_entropy"), self.target_entropy, optional=True)
        make_log_std_head(self.log_std_head)  # a known actor head
