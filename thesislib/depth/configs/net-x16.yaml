# MSRCNN(5,d,r) x16 for Table 3.7's x16 column (issue 11): warm-started from net-x8 (itself grown from net-x4-ft3) by
# networks.grow_factor (its three stages, then its last x2 stage once more), and fine-tuned at x16 on the thesis's 750
# training renders: 8 epochs of one random 192^2 patch per map (a 12^2 input; 93 steps of batch 8 per epoch), cosine
# decay 3e-4 -> 1.5e-5, seed 4. Loss, degradations (benchmark noise at x16), scaling and validation maps
# (val/00000-00004) as net-x4-ft3. python -m thesislib.depth.train --config <this>; all steps: net-x8-x16.sh.
model: {name: MSRCNN, n: 5, up: d, residual: true, width: 32, local_mean: 7}
factor: 16
init: data/weights/net-x8.pt
train: {dir: $HOME/.cache/thesislib/renders/v1, split: train, count: 750}
val: {dir: $HOME/.cache/thesislib/renders/v1, split: val, count: 5}
loss: {name: huber, eps: 0.0408}
lr: 0.0003
batch_size: 8
epochs: 8
lr_schedule: {name: cosine, epochs: 8, min_factor: 0.05}
patches_per_map: 1
patch_size: 192
seed: 4
degradations:
- {method: bicubic, noise: benchmark, weight: 0.8}
- {method: bicubic, noise: null, weight: 0.1}
- {method: nearest, noise: null, weight: 0.1}
val_degradation: {method: bicubic, noise: benchmark}
quantize: true
val_size: 384
val_metric: MAE
threads: 1
scaling:
  offset: 145.0
  scale: 25.0
  train_range: [70.0, 220.0]
out_dir: $HOME/.cache/thesislib/train/net-x16
