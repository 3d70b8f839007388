# PD-Net x4 from the fine-tuned Net with the thesis's K = 30 (issue 11): as pdnet-x4-ft.yaml (Both, from
# net-x4-ft) but K = 30 unrolled iterations, started from the Table 3.3 setting of NLHuber_7-L2 at K = 30
# (lam 100, eps 0.01, ratio 100; searched for net-x4), and 18 epochs (40 steps each; the run was stopped after 18 of a planned 24 when its memory passed 16 GB).
base: thesislib/depth/configs/net-x4-ft.yaml
init: net-x4-ft
strategy: both
n_iter: 30
variational: {lam: 100.0, eps: 0.01, ratio: 100.0, theta: 1.0}
sigma_c: 1.0
head_bias: 1.0e-3
lr_net: 1.0e-4
lr_head: 1.0e-3
lr_var: 1.0e-2
batch_size: 8
epochs: 18
patches_per_map: 4
patch_size: 128
val_size: 256
seed: 0
threads: 1
out_dir: $HOME/.cache/thesislib/train/pdnet-x4-ft-k30
