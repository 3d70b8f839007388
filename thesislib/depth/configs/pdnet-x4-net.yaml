# PD-Net x4, Table 3.5 strategy "net" (thesis §3.4.4): the shipped net-x4 + NLHuber_7-L2 with K
# unrolled primal-dual iterations, fine-tuned end to end (python -m thesislib.depth.pdnet train --config <this>).
# Data, degradations (80 % benchmark noise, 10 % noise-free bicubic, 10 % nearest), loss (Huber
# eps 0.0408 = 1.02 px) and validation maps: the Net's (base). Epoch 0 = the untrained PD-Net
# = Net + NLHuber_7 post-processing (W = 1) with the Table 3.3 setting found at K = 10.
# Reduced from the thesis to fit one CPU core: K = 10 instead of 30, batch 8 of 128^2 patches,
# 4 patches per map per epoch (15 steps per epoch), 20 epochs (300 steps; the first runs, before
# the fused layer: 4 epochs at ~8 s per step); validation on 256^2 crops of the 5 validation maps.
# The weight head's bias starts at head_bias = 1e-3 (W = e^-0.001 = 0.999): a head started at
# exactly 0 never trains (autograd's d|x|/dx = 0 at 0; the first runs' head stayed 0, W = 1). Learning rates (the thesis
# gives none for the fine-tuning): network 1e-4, weight head 1e-3, log(lambda, sigma, tau, theta) 1e-2.
base: thesislib/depth/configs/net-x4.yaml
init: net-x4
strategy: net
n_iter: 10
variational: {lam: 300.0, eps: 0.01, ratio: 100.0, theta: 1.0}
sigma_c: 1.0
head_bias: 1.0e-3
lr_net: 1.0e-4
lr_head: 1.0e-3
lr_var: 1.0e-2
batch_size: 8
epochs: 20
patches_per_map: 4
patch_size: 128
val_size: 256
seed: 0
threads: 1
out_dir: $HOME/.cache/thesislib/train/pdnet-x4-net
