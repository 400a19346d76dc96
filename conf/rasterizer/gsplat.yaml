# gsplat CUDA kernels (needs a CUDA device; on CPU use rasterizer=torch).
name: gsplat
params: {}
