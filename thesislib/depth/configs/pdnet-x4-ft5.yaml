# PD-Net x4, trained longer again (issue 11): pdnet-x4-ft4 (pdnet-x4-ft3 + 24 cosine epochs; its validation MAE fell
# until epoch 20) continued as it is for 24 more epochs, a second cosine cycle of all three learning rates down to 5 %,
# seed 2 (new patch draws). Data, loss and validation maps: net-x4-ft3's (the 750 renders, val/00000-00004); one random
# 128^2 patch per map per epoch (93 steps of batch 8); epoch 0 = pdnet-x4-ft4 itself.
# python -m thesislib.depth.pdnet train --config <this>; all steps: pdnet-x4-ft5.sh.
base: thesislib/depth/configs/net-x4-ft3.yaml
init: pdnet-x4-ft4
strategy: both
n_iter: 10
sigma_c: 1.0
lr_net: 1.0e-4
lr_head: 1.0e-3
lr_var: 1.0e-2
lr_schedule: {name: cosine, epochs: 24, min_factor: 0.05}
batch_size: 8
epochs: 24
patches_per_map: 1
patch_size: 128
val_size: 256
seed: 2
threads: 1
out_dir: $HOME/.cache/thesislib/train/pdnet-x4-ft5
