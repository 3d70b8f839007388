# PD-Net x4 from the Net trained on the 750 renders (issue 11): net-x4-ft3 + NLHuber_7-L2 with K = 10 unrolled
# iterations, Table 3.5 strategy Both, trained end to end as pdnet-x4-ft.yaml
# (python -m thesislib.depth.pdnet train --config <this>; all steps: pdnet-x4-ft3.sh).
# Data, degradations, loss and validation maps: net-x4-ft3's (the 750 training renders, val/00000-00004), one random
# 128^2 patch per map per epoch (94 steps of batch 8 per epoch); epoch 0 = net-x4-ft3 + NLHuber_7 post-processing
# with the Table 3.3 setting of net-x4 at K = 10 (not searched again for this Net). Learning rates and head_bias as
# pdnet-x4-ft.yaml. epochs: an upper bound (draws are functions of seed, epoch, index).
base: thesislib/depth/configs/net-x4-ft3.yaml
init: net-x4-ft3
strategy: both
n_iter: 10
variational: {lam: 300.0, eps: 0.01, ratio: 100.0, theta: 1.0}
sigma_c: 1.0
head_bias: 1.0e-3
lr_net: 1.0e-4
lr_head: 1.0e-3
lr_var: 1.0e-2
batch_size: 8
epochs: 6
patches_per_map: 1
patch_size: 128
val_size: 256
seed: 0
threads: 2
out_dir: $HOME/.cache/thesislib/train/pdnet-x4-ft3
