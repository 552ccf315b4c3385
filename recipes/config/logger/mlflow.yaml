# torchrl.record.loggers.MLFlowLogger (pip install torchrl_maple[mlflow])
type: mlflow
