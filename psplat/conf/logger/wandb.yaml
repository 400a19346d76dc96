# Weights & Biases (psplat/train/loggers.py). Each of mode / project / entity: this value when
# set (logger.mode=online), else W&B's environment variable (WANDB_MODE, WANDB_PROJECT,
# WANDB_ENTITY), else offline / psplat / your default entity. Offline needs no network;
# `wandb sync <run>/wandb/offline-run-*` uploads later.
_target_: psplat.train.loggers.wandb_logger
mode: null              # online | offline | disabled
project: null
entity: null
group: null             # null: the experiment's name (runs of one sweep side by side)
name: null              # null: the job's overrides
