# torchrl.record.loggers.WandbLogger (pip install torchrl_maple[wandb]; offline unless WANDB_MODE is set)
type: wandb
project: torchrl_maple
