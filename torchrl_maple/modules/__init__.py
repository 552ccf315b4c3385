"""Networks: the vectorised dynamics ensemble and MAPLE's context extractor."""

from torchrl_maple.modules.context import ContextExtractor
from torchrl_maple.modules.dynamics import GaussianEnsemble, default_num_elites, ensemble_td_module
from torchrl_maple.modules.ensemble import EnsembleLinear, EnsembleMLP
from torchrl_maple.modules.actor_critic import VALUE_CONTEXT as VALUE_CONTEXT  # noqa: E402,I001
from torchrl_maple.modules.actor_critic import make_actor as make_actor  # noqa: E402,I001
from torchrl_maple.modules.actor_critic import make_critic as make_critic  # noqa: E402,I001
