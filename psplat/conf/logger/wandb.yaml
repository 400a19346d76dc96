# Weights & Biases. Offline by default (no network needed); `logger.mode=online` with an API key.
_target_: psplat.train.loggers.wandb_logger
mode: offline
project: psplat
group: null             # null: the experiment's name (runs of one sweep side by side)
name: null              # null: the job's overrides
