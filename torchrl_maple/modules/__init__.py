"""Networks: MAPLE's context extractor and the actor-critic modules (the dynamics ensemble is
in :mod:`torchrl_maple.world_model`)."""

from torchrl_maple.modules.actor_critic import VALUE_CONTEXT as VALUE_CONTEXT
from torchrl_maple.modules.actor_critic import make_actor as make_actor
from torchrl_maple.modules.actor_critic import make_critic as make_critic
from torchrl_maple.modules.context import ContextExtractor as ContextExtractor
