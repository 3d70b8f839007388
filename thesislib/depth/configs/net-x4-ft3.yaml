# MSRCNN(5,d,r) x4, third fine-tuning (issue 11): net-x4-ft2 (net-x4 fine-tuned twice on 80 renders) continued on
# the thesis's 750 training renders (renders v1, train/00000-00749; §3.4: 750 training maps) with a cosine decay of
# the rate, 3e-4 -> 1.5e-5 over 16 epochs of 4 random 128^2 patches per map (187 steps per epoch, 3000 in all).
# Network, degradations, loss, scaling and validation maps (val/00000-00004) unchanged; seed 2 (new draws).
# It asks whether the training data is what limits the width-32 Net (net-x4-ft2: noisy Middlebury x4 MAE 1.040).
# python -m thesislib.depth.train --config <this>; all steps: net-x4-ft3.sh.
model: {name: MSRCNN, n: 5, up: d, residual: true, width: 32, local_mean: 7}
factor: 4
init: data/weights/net-x4-ft2.pt
train: {dir: $HOME/.cache/thesislib/renders/v1, split: train, count: 750}
val: {dir: $HOME/.cache/thesislib/renders/v1, split: val, count: 5}
loss: {name: huber, eps: 0.0408}
lr: 0.0003
batch_size: 16
epochs: 16
lr_schedule: {name: cosine, epochs: 16, min_factor: 0.05}
patches_per_map: 4
patch_size: 128
seed: 2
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
out_dir: $HOME/.cache/thesislib/train/net-x4-ft3
