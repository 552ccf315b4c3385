"""Export one step of a deployed policy as a self-contained program (paper Sec. 4.2).

One deployment step of MAPLE's adaptable policy is
``(s_t, a_{t-1}, h_{t-1}) -> (a_t, h_t)``: the GRU reads ``[s_t, a_{t-1}]`` from ``h_{t-1}``,
``z_t = tanh(W h_t)``, and the action is the actor's deterministic ``tanh`` mean rescaled to the
action bounds. :func:`export_policy` writes that step as a ``torch.export`` program (``.pt2``)
or a TorchScript module (``.pt``) that runs with torch alone, no ``torchrl_maple``, no torchrl::

    step = torch.export.load("policy.pt2").module()      # or torch.jit.load("policy.pt")
    h = torch.zeros(1, 1, hidden); a = torch.zeros(1, act_dim)
    a, h = step(obs, a, h)                                # each step

A memoryless policy (MOPO) keeps the same signature with a recurrent state of size 0. The spec
(dims, bounds, hidden shape) is stored in the file (``extra_files["policy.json"]``) and beside it
(``<out>.json``).
"""

from __future__ import annotations

import copy
import json
import os
from pathlib import Path

import torch
from torch import nn

from torchrl_maple.deploy.policy import DeployedPolicy, load_policy
from torchrl_maple.io import to_strict_json

FORMATS = ("torch.export", "torchscript")


class OneStepPolicy(nn.Module):
    """``forward(observation [B, O], prev_action [B, A], hidden [B, 1, H]) -> (action, hidden)``.

    Built from a :class:`DeployedPolicy` (weights copied); deterministic actions.
    """

    def __init__(self, policy: DeployedPolicy):
        super().__init__()
        spec = policy.spec
        actor = spec.extra.get("actor", "gaussian")
        if actor == "deterministic":  # TensorDictSequential(net -> param, TanhModule)
            self.net = copy.deepcopy(policy.actor[0].module)
        else:  # ProbabilisticActor: the net giving (loc, scale) of the TanhNormal
            self.net = copy.deepcopy(policy.actor.module[0].module)
        self.recurrent = policy.extractor is not None
        if self.recurrent:
            gru = policy.extractor.gru_module.gru
            for name in ("weight_ih_l0", "weight_hh_l0", "bias_ih_l0", "bias_hh_l0"):
                self.register_buffer(name[:-3], getattr(gru, name).detach().clone())
            self.head = copy.deepcopy(policy.extractor.module[2].module)
        low, high = torch.tensor(spec.action_low), torch.tensor(spec.action_high)
        self.register_buffer("scale", (high - low) / 2)
        self.register_buffer("shift", (high + low) / 2)
        self.eps = float(torch.finfo(torch.float32).resolution)

    def forward(
        self, observation: torch.Tensor, prev_action: torch.Tensor, hidden: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        if self.recurrent:
            hidden = self.gru_cell(torch.cat([observation, prev_action], -1), hidden[:, 0])
            loc, _ = self.net(self.head(hidden), observation)
            hidden = hidden.unsqueeze(1)
        else:
            out = self.net(observation)
            loc = out[0] if isinstance(out, tuple) else out
        squashed = torch.tanh(loc).clamp(-1 + self.eps, 1 - self.eps)
        return squashed * self.scale + self.shift, hidden

    def gru_cell(self, x: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        """One step of ``torch.nn.GRU`` (gates r, z, n), written out for export."""
        gi = x @ self.weight_ih.T + self.bias_ih
        gh = h @ self.weight_hh.T + self.bias_hh
        i_r, i_z, i_n = gi.chunk(3, -1)
        h_r, h_z, h_n = gh.chunk(3, -1)
        r, z = torch.sigmoid(i_r + h_r), torch.sigmoid(i_z + h_z)
        n = torch.tanh(i_n + r * h_n)
        return (1 - z) * n + z * h


def _example_inputs(policy: DeployedPolicy, batch: int = 2) -> tuple[torch.Tensor, ...]:
    spec = policy.spec
    hidden = policy.hidden_shape or (1, 0)
    return (
        torch.zeros(batch, spec.observation_dim),
        torch.zeros(batch, spec.action_dim),
        torch.zeros(batch, *hidden),
    )


def _format_of(out: str, fmt: str | None) -> str:
    if fmt is None:
        fmt = "torch.export" if out.endswith(".pt2") else "torchscript"
    if fmt not in FORMATS:
        raise ValueError(f"export format must be one of {FORMATS}, got {fmt!r}")
    return fmt


def export_policy(path, out, *, format: str | None = None, env_id: str | None = None) -> str:
    """Write one step of the policy at ``path`` (run dir, checkpoint or :class:`DeployedPolicy`).

    Args:
        path: what :func:`~torchrl_maple.load_policy` takes, or a loaded policy.
        out: the program file: ``*.pt2`` gives ``torch.export`` (``torch.export.load(out)``),
            anything else TorchScript (``torch.jit.load(out)``), unless ``format`` says.
        format: ``"torch.export"`` or ``"torchscript"``.
        env_id: passed to :func:`~torchrl_maple.load_policy`.

    Returns:
        ``out``; ``out + ".json"`` holds the signature and the policy spec.
    """
    policy = path if isinstance(path, DeployedPolicy) else load_policy(path, env_id=env_id)
    out = os.fspath(out)
    fmt = _format_of(out, format)
    step = OneStepPolicy(policy).eval()
    inputs = _example_inputs(policy)
    meta = {
        "format": fmt,
        "inputs": {
            "observation": [None, policy.spec.observation_dim],
            "prev_action": [None, policy.spec.action_dim],
            "hidden": [None, *(policy.hidden_shape or (1, 0))],
        },
        "outputs": ["action", "hidden"],
        "initial_state": "zeros (hidden and prev_action) at each episode start",
        "spec": policy.spec.to_dict(),
    }
    extra = {"policy.json": json.dumps(to_strict_json(meta), allow_nan=False)}
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    with torch.no_grad():
        if fmt == "torch.export":
            batch = torch.export.Dim("batch", min=1)
            program = torch.export.export(
                step, inputs, dynamic_shapes=({0: batch}, {0: batch}, {0: batch})
            )
            torch.export.save(program, out, extra_files=extra)
        else:
            scripted = torch.jit.trace(step, inputs)
            torch.jit.save(scripted, out, _extra_files=extra)
    Path(out + ".json").write_text(json.dumps(to_strict_json(meta), indent=2, allow_nan=False))
    return out
