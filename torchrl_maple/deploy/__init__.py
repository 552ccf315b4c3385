"""Deployment of trained policies: load, act, evaluate, export."""

import torchrl_maple.deploy.baselines  # noqa: F401  (registers the baselines' readers)
from torchrl_maple.deploy.export import OneStepPolicy as OneStepPolicy
from torchrl_maple.deploy.export import export_policy as export_policy
from torchrl_maple.deploy.policy import DeployedPolicy as DeployedPolicy
from torchrl_maple.deploy.policy import build_policy_modules as build_policy_modules
from torchrl_maple.deploy.policy import load_policy as load_policy
from torchrl_maple.deploy.spec import PolicyCheckpoint as PolicyCheckpoint
from torchrl_maple.deploy.spec import PolicyLoadError as PolicyLoadError
from torchrl_maple.deploy.spec import PolicySpec as PolicySpec
from torchrl_maple.deploy.spec import register_policy_reader as register_policy_reader
