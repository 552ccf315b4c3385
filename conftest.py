"""Root conftest: also applies to the package's doctests (``--doctest-modules``)."""

import torch

# One thread: two threads fighting over the CI machine's two cores are slower than one.
torch.set_num_threads(1)
