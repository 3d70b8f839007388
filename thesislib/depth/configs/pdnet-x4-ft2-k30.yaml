# PD-Net x4 with K = 30 from the second fine-tuned Net (issue 11): as pdnet-x4-ft-k30.yaml (strategy Both, NLHuber_7-L2
# started from the Table 3.3 K = 30 setting: lam 100, eps 0.01, ratio 100) but from net-x4-ft2 (its data, loss and
# degradations through `base`) and 8 epochs of 40 steps with a cosine decay of all three rates to 0.1x
# (pdnet-x4-ft-k30 selected its epoch 11 of 18 at constant rates). pdnet-x4-ft2-k30.sh runs it 4 epochs per process
# (--stop-after-epoch), which caps the memory the allocator keeps (pdnet-x4-ft-k30's one process grew to 16 GB).
base: thesislib/depth/configs/net-x4-ft2.yaml
init: data/weights/net-x4-ft2.pt
strategy: both
n_iter: 30
variational: {lam: 100.0, eps: 0.01, ratio: 100.0, theta: 1.0}
sigma_c: 1.0
head_bias: 1.0e-3
lr_net: 1.0e-4
lr_head: 1.0e-3
lr_var: 1.0e-2
batch_size: 8
epochs: 8
lr_schedule: {name: cosine, epochs: 8, min_factor: 0.1}
patches_per_map: 4
patch_size: 128
val_size: 256
seed: 0
threads: 1
out_dir: $HOME/.cache/thesislib/train/pdnet-x4-ft2-k30
