# PD-Net x2 (Table 3.7's x2 rows; issue 11): the shipped net-x2 + NLHuber_7-L2 with K = 10 unrolled
# iterations, Table 3.5 strategy Both (the best strategy at x4), trained end to end
# (python -m thesislib.depth.pdnet train --config <this>; all steps: pdnet-x2.sh).
# Data, degradations (60 % bicubic + benchmark noise, 30 % noise-free nearest, 10 % noise-free
# bicubic), loss and validation maps: net-x2's (base: 31 renders, 4 patches per map per epoch, 15
# steps of batch 8 per epoch). Epoch 0 = net-x2 + NLHuber_7 post-processing (W = 1) with the setting
# the K = 10 search of pdnet-table-3-3-x2.yaml selected (lam 300, eps 0.01, sigma/tau 100). Learning
# rates and head_bias as pdnet-x4-both.yaml; 20 epochs (300 steps) as pdnet-x4.
base: thesislib/depth/configs/net-x2.yaml
init: net-x2
strategy: both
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
out_dir: $HOME/.cache/thesislib/train/pdnet-x2
