"""torchrl_maple: MAPLE (offline Model-based Adaptable Policy LEarning) as TorchRL components.

Chen, Luo, Yu et al., "Offline Model-based Adaptable Policy Learning" (NeurIPS 2021).
"""

__version__ = "0.1.0"
