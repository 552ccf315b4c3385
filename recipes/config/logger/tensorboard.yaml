# torchrl.record.loggers.TensorboardLogger (pip install torchrl_maple[tensorboard])
type: tensorboard
