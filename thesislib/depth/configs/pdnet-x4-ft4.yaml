# PD-Net x4, trained longer (issue 11): pdnet-x4-ft3 (Both, K = 10, 558 steps from net-x4-ft3; its validation MAE was
# still falling) continued as it is (Net, weight head and learned lambda, sigma, tau, theta; `init` is a PD-Net) for
# 24 more epochs with a cosine decay of all three learning rates to 5 % (lr_schedule), seed 1 (new patch draws; seed 0
# would repeat pdnet-x4-ft3's first 6 epochs). Data, loss and validation maps: net-x4-ft3's (the 750 renders,
# val/00000-00004); one random 128^2 patch per map per epoch (93 steps of batch 8); epoch 0 = pdnet-x4-ft3 itself.
# python -m thesislib.depth.pdnet train --config <this>; all steps: pdnet-x4-ft4.sh.
base: thesislib/depth/configs/net-x4-ft3.yaml
init: pdnet-x4-ft3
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
seed: 1
threads: 1
out_dir: $HOME/.cache/thesislib/train/pdnet-x4-ft4
