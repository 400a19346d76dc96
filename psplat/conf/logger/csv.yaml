# Lightning's CSV logger (metrics.csv) plus image panels as PNGs next to it.
_target_: psplat.train.loggers.csv_logger
name: csv               # the folder under the run: <run>/csv/version_*/metrics.csv
