# torchrl.record.loggers.TensorboardLogger (pip install tensorboard)
type: tensorboard
