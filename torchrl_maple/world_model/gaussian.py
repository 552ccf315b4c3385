"""MAPLE's dynamics ensemble (paper Sec. 4.3, App. B.2.1; MOPO's probabilistic ensemble).

Each member ``i`` is a Gaussian ``T_i(r, s' - s | s, a) = N(mu_i, diag(exp(lv_i)))`` over
``[reward, delta observation]``. Inputs are standardised with the training data's statistics;
the log-variance is kept inside learned soft bounds shared by all members::

    lv = max_lv - softplus(max_lv - lv);  lv = min_lv + softplus(lv - min_lv)

Rollouts (:meth:`GaussianEnsemble.sample_step`) run every member on every row, because MAPLE's
penalty ``U = max_i ||std_i(s, a)||_2`` needs all of them, but sample only the Gaussian of the
member each row follows. They work on row chunks with reused activation buffers, so the
``[E, chunk, hidden]`` temporaries stay in cache and nothing is allocated per layer.
"""

from __future__ import annotations

import math

import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torch.nn import functional as F

from torchrl_maple import keys as K
from torchrl_maple.precision import compute_dtype
from torchrl_maple.world_model.ensemble import EnsembleLinear, EnsembleMLP

PRED_MEAN = "pred_mean"
"""Key of the ensemble's predicted mean ``[B, E, 1 + obs_dim]`` (TensorDict face)."""
PRED_LOGVAR = "pred_logvar"


def default_num_elites(num_members: int) -> int:
    """MAPLE/MOPO's rule ``int(m / 7 * 5)`` (20 -> 14, 7 -> 5, 200 -> 142), at least 1."""
    return max(1, int(num_members / 7 * 5))


class GaussianEnsemble(nn.Module):
    """An ensemble of ``num_members`` Gaussian dynamics models (reward first, then delta obs).

    Args:
        obs_dim: observation size ``do``.
        act_dim: action size ``da``.
        num_members: ``m`` (MAPLE: 20; MAPLE-200: 200; MOPO: 7).
        num_elites: ``k``; default ``int(m / 7 * 5)``.
        hidden: hidden width (200).
        layers: hidden layers (4).
        max_logvar_init: initial upper soft bound of the log-variance (0.5).
        min_logvar_init: initial lower soft bound (-10).
        stats: optional ``DatasetStats`` to set the input normaliser from.

    Examples:
        >>> model = GaussianEnsemble(3, 1, num_members=4, hidden=8, layers=2)
        >>> mean, logvar = model(torch.zeros(5, 3), torch.zeros(5, 1))
        >>> mean.shape, logvar.shape, model.elites.tolist()
        (torch.Size([4, 5, 4]), torch.Size([4, 5, 4]), [0, 1])
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        *,
        num_members: int = 20,
        num_elites: int | None = None,
        hidden: int = 200,
        layers: int = 4,
        max_logvar_init: float = 0.5,
        min_logvar_init: float = -10.0,
        stats=None,
    ):
        super().__init__()
        if obs_dim < 1 or act_dim < 1:
            raise ValueError(f"obs_dim and act_dim must be >= 1, got {obs_dim}, {act_dim}")
        if int(num_members) < 1:
            raise ValueError(f"num_members must be >= 1, got {num_members}")
        num_elites = default_num_elites(num_members) if num_elites is None else int(num_elites)
        if not 1 <= num_elites <= num_members:
            raise ValueError(
                f"num_elites must be in [1, num_members={num_members}], got {num_elites}"
            )
        self.obs_dim, self.act_dim, self.num_members = obs_dim, act_dim, num_members
        self.num_elites, self.hidden, self.layers = num_elites, hidden, layers
        self.out_dim = 1 + obs_dim
        in_dim = obs_dim + act_dim
        self.trunk = EnsembleMLP(
            in_dim, 2 * self.out_dim, num_members=num_members, hidden=hidden, layers=layers
        )
        self.max_logvar = nn.Parameter(torch.full((1, 1, self.out_dim), float(max_logvar_init)))
        self.min_logvar = nn.Parameter(torch.full((1, 1, self.out_dim), float(min_logvar_init)))
        self.register_buffer("input_mean", torch.zeros(in_dim))
        self.register_buffer("input_std", torch.ones(in_dim))
        self.register_buffer("elites", torch.arange(num_elites, dtype=torch.long))
        if stats is not None:
            self.set_normalizer(stats)

    # ------------------------------------------------------------------ configuration
    def config(self) -> dict:
        """The constructor arguments (saved with the weights)."""
        return {
            "obs_dim": self.obs_dim,
            "act_dim": self.act_dim,
            "num_members": self.num_members,
            "num_elites": self.num_elites,
            "hidden": self.hidden,
            "layers": self.layers,
        }

    def set_normalizer(self, stats) -> None:
        """Input standardisation from a ``DatasetStats`` or a ``(mean, std)`` pair ``[do + da]``.

        A std below 1e-12 is replaced by 1 (as the reference code does).
        """
        if isinstance(stats, tuple | list):
            mean, std = (torch.as_tensor(t, dtype=torch.float32) for t in stats)
        else:
            mean = torch.cat([stats.obs_mean, stats.action_mean]).float()
            std = torch.cat([stats.obs_std, stats.action_std]).float()
        if mean.shape != self.input_mean.shape or std.shape != self.input_std.shape:
            raise ValueError(
                f"normaliser of shape {tuple(mean.shape)} does not fit obs_dim + act_dim = "
                f"{self.obs_dim} + {self.act_dim}; pass the stats of a dataset with these dims"
            )
        self.input_mean.copy_(mean)
        self.input_std.copy_(torch.where(std < 1e-12, torch.ones_like(std), std))

    def set_elites(self, elites) -> None:
        elites = torch.as_tensor(elites, dtype=torch.long).reshape(-1)
        if (
            elites.numel() != self.num_elites
            or elites.min() < 0
            or elites.max() >= self.num_members
        ):
            raise ValueError(
                f"elites must be {self.num_elites} indices in [0, {self.num_members}), "
                f"got {elites.tolist()}"
            )
        self.elites.copy_(elites)

    # ------------------------------------------------------------------ forward
    def normalize_inputs(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """``[*, do] x [*, da] -> [*, do + da]`` standardised."""
        if obs.shape[-1] != self.obs_dim or act.shape[-1] != self.act_dim:
            raise ValueError(
                f"GaussianEnsemble expects observation [..., {self.obs_dim}] and action "
                f"[..., {self.act_dim}], got {tuple(obs.shape)} and {tuple(act.shape)}"
            )
        x = torch.cat([obs, act], dim=-1)
        return (x - self.input_mean) / self.input_std

    def bound_logvar(self, logvar: torch.Tensor) -> torch.Tensor:
        """The soft log-variance bounds (differentiable in ``max_logvar`` and ``min_logvar``)."""
        logvar = self.max_logvar - F.softplus(self.max_logvar - logvar)
        return self.min_logvar + F.softplus(logvar - self.min_logvar)

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``obs [B, do]`` or ``[E, B, do]``, ``act`` alike -> ``(mean, logvar) [E, B, 1 + do]``.

        Under ``torchrl_maple.precision.autocast("bf16")`` the trunk's products run in bfloat16;
        its output is cast back to float32 before the log-variance bounds, so ``mean`` and
        ``logvar`` are always float32.
        """
        out = self.trunk(self.normalize_inputs(obs, act)).float()
        mean, logvar = out.split(self.out_dim, dim=-1)
        return mean, self.bound_logvar(logvar)

    @property
    def output_layer(self) -> EnsembleLinear:
        return self.trunk.output_layer

    def weight_decays(self) -> list[float]:
        """Per-layer L2 coefficients of the reference (2.5e-5, 5e-5, 7.5e-5, ..., 1e-4 output)."""
        base = [2.5e-5, 5e-5, 7.5e-5, 7.5e-5]
        hidden = [base[min(i, len(base) - 1)] for i in range(self.layers)]
        return [*hidden, 1e-4]

    def flops_per_row(self) -> int:
        return self.trunk.flops_per_row()

    @torch.no_grad()
    def sample_step(
        self,
        obs: torch.Tensor,
        act: torch.Tensor,
        member: torch.Tensor,
        *,
        penalty_members: torch.Tensor | None = None,
        chunk_size: int | None = None,
        member_block: int = 20,
        generator: torch.Generator | None = None,
        precision: str = "fp32",
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """One imagined step of ``N`` rows, row ``n`` following member ``member[n]``.

        The work is tiled in row chunks x member blocks, so that each block's
        ``[block, chunk, hidden]`` activations stay in cache whatever E is (E = 200 runs the
        same kernels as E = 20, ten times); the penalty is a running max over the blocks.

        Args:
            obs: ``[N, do]``; act: ``[N, da]``; member: ``[N]`` member ids.
            penalty_members: the members the penalty maxes over (default all); ``member`` must
                be among them. Only these members are computed.
            chunk_size: rows per chunk; default :func:`auto_chunk_size` of the block size.
            member_block: members per block (20).
            generator: optional RNG for the Gaussian noise.
            precision: ``"fp32"``, ``"bf16"`` or ``"auto"`` (bf16 where the hardware has it:
                :func:`~torchrl_maple.precision.resolve_precision`); bf16: the hidden layers
                and the output layer's product in bfloat16 (weights cast once per call); the
                log-variance bounds, the std, the penalty's running max, the sample and the
                noise stay float32.

        Returns:
            ``reward [N, 1]``, ``delta [N, do]`` sampled from the chosen member's Gaussian, and
            ``std_norm [N, 1] = max_i ||exp(lv_i / 2)||_2`` over ``penalty_members`` (unclipped).
        """
        dtype = compute_dtype(precision, obs.device)
        device = obs.device
        members = torch.arange(self.num_members, device=device)
        if penalty_members is not None:
            members = penalty_members.to(device)
        lut = torch.full((self.num_members,), -1, dtype=torch.long, device=device)
        lut[members] = torch.arange(members.numel(), device=device)
        pos = lut[member]
        if (pos < 0).any():
            raise ValueError("sample_step: some rows follow a member outside penalty_members")
        layers = self.trunk.linear_layers
        if penalty_members is None:  # views, no copy (fp32)
            weights = [(lin.weight, lin.bias) for lin in layers]
        else:
            weights = [(lin.weight[members], lin.bias[members]) for lin in layers]
        weights = [(w.to(dtype), b.to(dtype)) for w, b in weights]
        n_rows, e = obs.shape[0], members.numel()
        block = max(1, min(int(member_block), e))
        size = torch.finfo(dtype).bits // 8
        chunk = auto_chunk_size(block, size) if chunk_size is None else int(chunk_size)
        out = obs.new_empty(n_rows, 2 * self.out_dim)
        norm = obs.new_full((n_rows,), -1.0)
        bufs = [
            obs.new_empty(block, min(chunk, n_rows), self.hidden, dtype=dtype) for _ in range(2)
        ]
        blocks = [_block_weights(weights, e0, block) for e0 in range(0, e, block)]
        for start in range(0, n_rows, chunk):  # tiling loops: row chunks x member blocks
            rows = slice(start, start + chunk)
            x = self.normalize_inputs(obs[rows], act[rows]).to(dtype)
            for e0, sub in zip(range(0, e, block), blocks):
                self._block_step(x, sub, bufs, pos[rows] - e0, out[rows], norm[rows])
        mean, logvar = out.split(self.out_dim, dim=-1)
        noise = torch.randn(mean.shape, generator=generator, device=device, dtype=mean.dtype)
        sample = mean.addcmul_(logvar.mul_(0.5).exp_(), noise)
        return sample[:, :1], sample[:, 1:], norm.sqrt_().unsqueeze(-1)

    def _block_step(self, x, weights, bufs, pos, out, norm) -> None:
        """Members of one block on one row chunk: update ``norm`` (running max of the summed
        variance) and write ``out = [mean, logvar]`` of the rows whose member ``pos`` is here."""
        n, size = x.shape[0], weights[-1][0].shape[0]
        h = _ensemble_features(x, weights[:-1], bufs, size)
        w_out, b_out = weights[-1]
        y = torch.baddbmm(b_out, h, w_out).float()  # [size, n, 2 * out], float32
        logvar = self.bound_logvar(y[..., self.out_dim :])
        torch.maximum(norm, logvar.exp().sum(-1).amax(0), out=norm)
        here = (pos >= 0) & (pos < size)
        if here.all():
            idx = torch.arange(n, device=x.device)
            out[:, : self.out_dim] = y[pos, idx, : self.out_dim]
            out[:, self.out_dim :] = logvar[pos, idx]
        elif here.any():
            idx = here.nonzero().squeeze(-1)
            out[idx, : self.out_dim] = y[pos[idx], idx, : self.out_dim]
            out[idx, self.out_dim :] = logvar[pos[idx], idx]


def auto_chunk_size(num_members: int, element_size: int = 4) -> int:
    """Rows per rollout chunk for a block of ``num_members``: the power of two below
    ``6400 / E`` for float32 activations (``25600 / (E * element_size)`` bytes-wise), in
    ``[64, 1024]`` (measured here: 20 members -> 256 rows in float32, 512 in bfloat16)."""
    rows = 25600 / (max(num_members, 1) * max(int(element_size), 1))
    return int(min(1024, max(64, 2 ** math.floor(math.log2(rows)))))


def _block_weights(weights: list, e0: int, size: int) -> list:
    """The members ``e0 : e0 + size`` of every layer (views); the first layer flattened to
    ``[in, size * hidden]`` so that a shared input needs one dense matmul."""
    sub = [(w[e0 : e0 + size], b[e0 : e0 + size]) for w, b in weights]
    w0, b0 = sub[0]
    sub[0] = (w0.transpose(0, 1).reshape(w0.shape[1], -1), b0.transpose(0, 1).reshape(1, -1))
    return sub


def _ensemble_features(x: torch.Tensor, weights: list, bufs: list, size: int) -> torch.Tensor:
    """Hidden layers of one block (``_block_weights``) on a shared input ``x [n, in]``, in place.

    Layer 1 is one ``addmm`` into ``[n, size * hidden]``, read by layer 2 as the strided view
    ``[size, n, hidden]``; the others are one ``baddbmm`` each into the reused buffers.
    """
    w0, b0 = weights[0]
    n, hidden = x.shape[0], bufs[0].shape[-1]
    flat = bufs[0].view(-1)[: n * size * hidden].view(n, size * hidden)
    h = torch.addmm(b0, x, w0, out=flat)
    F.silu(h, inplace=True)
    h = h.view(n, size, hidden).transpose(0, 1)
    for i, (w, b) in enumerate(weights[1:], start=1):
        h = torch.baddbmm(b, h, w, out=bufs[i % 2][:size, :n])
        F.silu(h, inplace=True)
    return h


class _EnsembleFace(nn.Module):
    def __init__(self, model: GaussianEnsemble):
        super().__init__()
        self.model = model

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        batch = obs.shape[:-1]
        mean, logvar = self.model(obs.reshape(-1, obs.shape[-1]), act.reshape(-1, act.shape[-1]))
        shape = (*batch, self.model.num_members, self.model.out_dim)
        return mean.transpose(0, 1).reshape(shape), logvar.transpose(0, 1).reshape(shape)


def ensemble_td_module(
    model: GaussianEnsemble,
    *,
    in_keys=(K.OBSERVATION, K.ACTION),
    out_keys=(PRED_MEAN, PRED_LOGVAR),
) -> TensorDictModule:
    """A ``TensorDictModule`` reading ``observation``, ``action`` ``[*B, F]`` and writing the
    ensemble's mean and log-variance as ``[*B, E, 1 + do]`` (member dim after the batch dims).

    Examples:
        >>> from tensordict import TensorDict
        >>> face = ensemble_td_module(GaussianEnsemble(3, 1, num_members=2, hidden=8, layers=1))
        >>> td = TensorDict({"observation": torch.zeros(5, 3), "action": torch.zeros(5, 1)}, [5])
        >>> td = face(td)
        >>> td["pred_mean"].shape
        torch.Size([5, 2, 4])
    """
    return TensorDictModule(_EnsembleFace(model), in_keys=list(in_keys), out_keys=list(out_keys))
