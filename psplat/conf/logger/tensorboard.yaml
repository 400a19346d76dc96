# TensorBoard through Lightning's TensorBoardLogger: <run>/tensorboard/version_*/ (event files;
# hparams.yaml holds the resolved config). Needs the extra: pip install 'psplat[tensorboard]'.
# View with `tensorboard --logdir <run or outputs/>`.
_target_: psplat.train.loggers.tensorboard_logger
name: tensorboard       # the folder under the run
