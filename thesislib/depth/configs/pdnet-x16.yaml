# PD-Net x16 (Table 3.7's x16 rows; issue 11): net-x16 + NLHuber_7-L2 with K = 10 unrolled iterations, Table 3.5
# strategy Both (the best at x4), trained end to end (python -m thesislib.depth.pdnet train --config <this>; all
# steps: pdnet-x8-x16.sh). Data, degradations, loss and validation maps: net-x16's (the 750 renders,
# val/00000-00004), one random 192^2 patch per map per epoch (a 12^2 input; 93 steps of batch 8). Epoch 0 = net-x16 +
# NLHuber_7 post-processing (W = 1) with the setting the K = 10 search of pdnet-table-3-3-x16.yaml selected (lam 100,
# eps 0.01, sigma/tau 100). Learning rates and head_bias as pdnet-x4-ft3.yaml, with a cosine decay over the 2 epochs
# (186 steps). Validation on 512^2 crops (a 32^2 input: super_resolve needs at least the network's receptive field,
# 28 input pixels; 256^2 crops would give 16^2).
base: thesislib/depth/configs/net-x16.yaml
init: net-x16
strategy: both
n_iter: 10
variational: {lam: 100.0, eps: 0.01, ratio: 100.0, theta: 1.0}
sigma_c: 1.0
head_bias: 1.0e-3
lr_net: 1.0e-4
lr_head: 1.0e-3
lr_var: 1.0e-2
lr_schedule: {name: cosine, epochs: 2, min_factor: 0.1}
batch_size: 8
epochs: 2
patches_per_map: 1
patch_size: 192
val_size: 512
seed: 0
threads: 1
out_dir: $HOME/.cache/thesislib/train/pdnet-x16
