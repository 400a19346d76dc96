# Weights & Biases. Offline by default (no network needed); `logger.mode=online` with an API key.
kind: wandb
mode: offline
project: psplat
group: null
name: null
