# PD-Net x4 from the fine-tuned Net (issue 11): net-x4-ft (net-x4 continued on all 80 renders,
# net-x4-ft.yaml) + NLHuber_7-L2 with K = 10 unrolled iterations, Table 3.5 strategy Both (the best
# strategy of the Table 3.5 runs from net-x4), trained end to end
# (python -m thesislib.depth.pdnet train --config <this>; all steps: pdnet-x4-ft.sh).
# Data, degradations, loss and validation maps: net-x4-ft's (base: 80 renders, 4 patches per map per
# epoch, so 40 steps per epoch of batch 8); epoch 0 = net-x4-ft + NLHuber_7 post-processing with the
# Table 3.3 setting of net-x4 at K = 10 (not searched again for this Net). Learning rates and
# head_bias as pdnet-x4-both.yaml. epochs: an upper bound (draws are functions of seed, epoch, index).
base: thesislib/depth/configs/net-x4-ft.yaml
init: net-x4-ft
strategy: both
n_iter: 10
variational: {lam: 300.0, eps: 0.01, ratio: 100.0, theta: 1.0}
sigma_c: 1.0
head_bias: 1.0e-3
lr_net: 1.0e-4
lr_head: 1.0e-3
lr_var: 1.0e-2
batch_size: 8
epochs: 12
patches_per_map: 4
patch_size: 128
val_size: 256
seed: 0
threads: 1
out_dir: $HOME/.cache/thesislib/train/pdnet-x4-ft
