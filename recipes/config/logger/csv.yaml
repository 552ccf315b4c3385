# torchrl.record.loggers.CSVLogger into <run dir>/logs
type: csv
