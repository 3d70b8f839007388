# MSRCNN(5,d,r) x8 for Table 3.7's x8 column (issue 11): warm-started from net-x4-ft3 (the x4 Net trained on the 750
# renders) by networks.grow_factor (its two stages, then its last x2 stage once more; init of another factor), and
# fine-tuned at x8 on the thesis's 750 training renders: 10 epochs of 2 random 128^2 patches per map (93 steps of batch
# 16 per epoch), cosine decay 3e-4 -> 1.5e-5, seed 3. Loss, degradations (benchmark noise at x8), scaling and
# validation maps (val/00000-00004) as net-x4-ft3. python -m thesislib.depth.train --config <this>; all: net-x8.sh.
model: {name: MSRCNN, n: 5, up: d, residual: true, width: 32, local_mean: 7}
factor: 8
init: data/weights/net-x4-ft3.pt
train: {dir: $HOME/.cache/thesislib/renders/v1, split: train, count: 750}
val: {dir: $HOME/.cache/thesislib/renders/v1, split: val, count: 5}
loss: {name: huber, eps: 0.0408}
lr: 0.0003
batch_size: 16
epochs: 10
lr_schedule: {name: cosine, epochs: 10, min_factor: 0.05}
patches_per_map: 2
patch_size: 128
seed: 3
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
out_dir: $HOME/.cache/thesislib/train/net-x8
