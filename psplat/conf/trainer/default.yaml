max_steps: 1500
val_every: 500          # steps between validations on held-out RGB
log_every: 20
checkpoint_every: 500
accelerator: auto       # cpu here; cuda where present
num_threads: 0          # 0 = torch's default
progress_bar: true
means_lr_final_ratio: 0.01
background: [0.0, 0.0, 0.0]
