# Pure-torch reference rasterizer: runs on CPU (and CUDA), differentiable by autograd.
name: torch
params: {}
