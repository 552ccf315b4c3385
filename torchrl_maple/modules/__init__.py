"""Networks: the vectorised dynamics ensemble and MAPLE's context extractor."""

from torchrl_maple.modules.context import ContextExtractor
from torchrl_maple.modules.dynamics import GaussianEnsemble, default_num_elites, ensemble_td_module
from torchrl_maple.modules.ensemble import EnsembleLinear, EnsembleMLP
