# torchrl.record.loggers.WandbLogger (pip install wandb; offline unless WANDB_MODE is set)
type: wandb
project: torchrl_maple
