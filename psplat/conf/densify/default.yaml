# @package base.densify
# Densification (gsplat DefaultStrategy: clone / split / prune) with a cap on the Gaussian count,
# shared by every base; override as base.densify.<key>=..., or densify=none to switch it off.
# The node is the densifier's constructor call (Hydra _target_); the values are its defaults.
_target_: psplat.bases.densify.Densifier
enabled: true
max_gaussians: 40000
refine_start_iter: 300
refine_stop_iter: ${trainer.max_steps}   # densify for the whole run, however long
refine_every: 100
reset_every: 1000000   # no opacity reset in short CPU schedules
grow_grad2d: 2.0e-4
prune_opa: 0.005
