"""Hidden-state visualisation of a MAPLE run (paper Sec. 6.5, Fig. 11).

    python recipes/hidden_states.py run_dir=DIR [out=DIR] [num_states=10000] [members=10]

From ``num_states`` offline start states (with the data's inferred recurrent states, as training
rollouts start), rolls the adaptable policy for ``horizon`` steps in each of ``members`` ensemble
members and writes ``hidden_states_y.png`` (mean absolute context ``|z| / dim(z)`` per step and
member), ``hidden_states_pca.png`` (2-D PCA of the contexts at ``pca_steps``, coloured by member)
and the numbers behind them, ``hidden_states.json``. The three files are checked before any
rollout (an existing one is refused unless ``overwrite=true``) and written atomically.
"""

from __future__ import annotations

import io
import logging
from pathlib import Path

import matplotlib
import torch
from omegaconf import DictConfig

from torchrl_maple import keys as K
from torchrl_maple.cli import recipe
from torchrl_maple.configs.recipes import HiddenStatesConfig
from torchrl_maple.data.convert import read_dataset
from torchrl_maple.deploy.hidden_states import context_statistics, rollout_contexts
from torchrl_maple.deploy.runs import check_run_dir, load_run
from torchrl_maple.envs import default_clip_bounds
from torchrl_maple.errors import ConfigError
from torchrl_maple.io import atomic_write_bytes, atomic_write_json, check_output_file
from torchrl_maple.trainers.maple import offline_hidden_states
from torchrl_maple.world_model.file_format import load_world_model

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

log = logging.getLogger(__name__)


def _inputs(cfg: DictConfig):
    policy = load_run(cfg.run_dir)
    if policy.extractor is None:
        raise ConfigError(
            "run_dir",
            cfg.run_dir,
            f"a {policy.spec.algo} run: its policy has no context to visualise",
            "pass the run directory of an algo=maple (or maple200) run",
        )
    data_path = cfg.dataset_path or policy.spec.extra.get("dataset")
    model_path = (
        cfg.world_model_path
        or policy.spec.extra.get("world_model")
        or Path(policy.run_dir) / "world_model.pt"
    )
    if not data_path:
        raise ConfigError(
            "dataset_path",
            None,
            f"the run {policy.run_dir} does not name its dataset",
            "dataset_path=FILE",
        )
    dataset = read_dataset(data_path, env_id=policy.spec.env_id)  # D4RL file or Minari
    return policy, dataset, load_world_model(model_path, dataset)


def _members(model, count: int) -> torch.Tensor:
    order = model.elites.tolist() + [i for i in range(model.num_members) if i not in model.elites]
    return torch.tensor(order[: min(count, model.num_members)])


def _starts(cfg: DictConfig, policy, dataset):
    gen = torch.Generator().manual_seed(int(cfg.seed))
    idx = torch.randint(len(dataset), (int(cfg.num_states),), generator=gen)
    starts = dataset.data[idx].select(K.OBSERVATION, K.PREV_ACTION)
    if cfg.start_hidden == "offline":
        starts[policy.hidden_key] = offline_hidden_states(policy.extractor, dataset.data)[idx]
    else:
        starts[policy.hidden_key] = torch.zeros(len(idx), *policy.hidden_shape)
    return starts, gen


def _plot_y(stats: dict, members: list[int], path: Path, title: str) -> None:
    y, sd = torch.tensor(stats["y_mean"]), torch.tensor(stats["y_std"])
    err = sd / stats["num_states"] ** 0.5
    fig, ax = plt.subplots(figsize=(6, 4))
    for j, member in enumerate(members):
        ax.errorbar(
            stats["steps"],
            y[:, j],
            yerr=err[:, j],
            marker="o",
            ms=3,
            capsize=2,
            label=f"model {member}",
        )
    ax.set(xlabel="step i", ylabel="y_i = |z_i| / dim(Z)  (mean +- s.e. over states)", title=title)
    ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    _save_figure(fig, path)


def _save_figure(fig, path: Path) -> None:
    """``fig`` as a PNG at ``path``, atomically."""
    buffer = io.BytesIO()
    fig.savefig(buffer, dpi=120, format="png")
    plt.close(fig)
    atomic_write_bytes(buffer.getvalue(), path)


def _plot_pca(stats: dict, members: list[int], path: Path, title: str) -> None:
    steps = list(stats["pca"])
    fig, axes = plt.subplots(1, len(steps), figsize=(4 * len(steps), 4), squeeze=False)
    for ax, step in zip(axes[0], steps, strict=True):
        part = stats["pca"][step]
        for j, member in enumerate(members):
            xy = torch.tensor(part["coords"][j])
            ax.scatter(xy[:, 0], xy[:, 1], s=3, alpha=0.5, label=f"model {member}")
        ev = part["explained"]
        ax.set(
            title=f"step {step} (PC var {ev[0]:.2f}, {ev[-1]:.2f})", xlabel="PC 1", ylabel="PC 2"
        )
    axes[0][0].legend(fontsize=6, markerscale=3)
    fig.suptitle(title)
    fig.tight_layout()
    _save_figure(fig, path)


OUTPUTS = ("hidden_states_y.png", "hidden_states_pca.png", "hidden_states.json")


def check_outputs(cfg: DictConfig, run_dir) -> Path:
    """The folder ``out`` (default: the run directory) and its three files, checked before any
    rollout: an existing file is refused unless ``overwrite=true``, a folder where a file goes
    is refused."""
    if not isinstance(cfg.overwrite, bool):
        raise ConfigError("overwrite", cfg.overwrite, "must be true or false", "overwrite=true")
    out = Path(str(cfg.out or run_dir))
    for name in OUTPUTS:
        check_output_file(out / name, "out", overwrite=cfg.overwrite)
    return out


@recipe("hidden_states")
def main(cfg: DictConfig) -> dict:
    HiddenStatesConfig.from_config(cfg)  # counts, steps, files: before the run is loaded
    check_run_dir("run_dir", cfg.get("run_dir"), checkpoint=True)  # it has a checkpoint
    torch.set_num_threads(int(cfg.threads))
    if cfg.out:  # an explicit folder: its files are checked before the run is loaded
        check_outputs(cfg, cfg.out)
    policy, dataset, model = _inputs(cfg)
    out = check_outputs(cfg, policy.run_dir)
    members = _members(model, int(cfg.members))
    starts, gen = _starts(cfg, policy, dataset)
    contexts = rollout_contexts(
        policy,
        model,
        starts,
        members,
        horizon=int(cfg.horizon),
        deterministic=bool(cfg.deterministic),
        clip_bounds=default_clip_bounds(dataset.stats),
        generator=gen,
    )
    stats = context_statistics(contexts, tuple(cfg.pca_steps), seed=int(cfg.seed))
    stats.update(
        members=members.tolist(),
        num_states=int(cfg.num_states),
        run_dir=policy.run_dir,
        env_id=policy.spec.env_id,
        dataset=str(dataset.path),
        start_hidden=cfg.start_hidden,
    )
    out.mkdir(parents=True, exist_ok=True)
    title = f"{policy.spec.algo} on {Path(str(dataset.path)).stem}"
    _plot_y(stats, members.tolist(), out / OUTPUTS[0], title)
    _plot_pca(stats, members.tolist(), out / OUTPUTS[1], title)
    atomic_write_json(stats, out / "hidden_states.json")
    sep = ", ".join(f"{s:.2f}" for s in stats["separation"])
    log.info("separation (between-member share of z variance) per step: %s -> %s", sep, out)
    return stats


if __name__ == "__main__":
    main()
