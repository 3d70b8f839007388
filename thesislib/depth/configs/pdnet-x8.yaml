# PD-Net x8 (Table 3.7's x8 rows; issue 11): net-x8 + NLHuber_7-L2 with K = 10 unrolled iterations, Table 3.5 strategy
# Both (the best at x4), trained end to end (python -m thesislib.depth.pdnet train --config <this>; all steps:
# pdnet-x8-x16.sh). Data, degradations, loss and validation maps: net-x8's (the 750 renders, val/00000-00004), one
# random 128^2 patch per map per epoch (93 steps of batch 8). Epoch 0 = net-x8 + NLHuber_7 post-processing (W = 1)
# with the setting the K = 10 search of pdnet-table-3-3-x8.yaml selected (lam 300, eps 0.01, sigma/tau 100). Learning
# rates and head_bias as pdnet-x4-ft3.yaml, with a cosine decay over the 4 epochs (372 steps).
base: thesislib/depth/configs/net-x8.yaml
init: net-x8
strategy: both
n_iter: 10
variational: {lam: 300.0, eps: 0.01, ratio: 100.0, theta: 1.0}
sigma_c: 1.0
head_bias: 1.0e-3
lr_net: 1.0e-4
lr_head: 1.0e-3
lr_var: 1.0e-2
lr_schedule: {name: cosine, epochs: 4, min_factor: 0.1}
batch_size: 8
epochs: 4
patches_per_map: 1
patch_size: 128
val_size: 256
seed: 0
threads: 1
out_dir: $HOME/.cache/thesislib/train/pdnet-x8
