"""Networks: the vectorised dynamics ensemble and MAPLE's context extractor."""

from torchrl_maple.modules.context import ContextExtractor as ContextExtractor  # noqa: I001
from torchrl_maple.modules.dynamics import GaussianEnsemble as GaussianEnsemble
from torchrl_maple.modules.dynamics import default_num_elites as default_num_elites
from torchrl_maple.modules.dynamics import ensemble_td_module as ensemble_td_module
from torchrl_maple.modules.ensemble import EnsembleLinear as EnsembleLinear
from torchrl_maple.modules.ensemble import EnsembleMLP as EnsembleMLP
from torchrl_maple.modules.actor_critic import VALUE_CONTEXT as VALUE_CONTEXT  # noqa: E402,I001
from torchrl_maple.modules.actor_critic import make_actor as make_actor  # noqa: E402,I001
from torchrl_maple.modules.actor_critic import make_critic as make_critic  # noqa: E402,I001
