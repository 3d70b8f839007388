# MSRCNN(5,d,r) x2, Huber eps=0.004: the shipped net-x2 (data/weights/net-x2.md).
# The recipe of net-x4.yaml (width 32 instead of 64, the same 31 rendered maps instead of 750,
# 16 patches per map per epoch, 5 validation maps, units (d - 145)/25, 7x7 local mean removed,
# Huber eps 0.0408 = the thesis's 0.004 on the d/255 scale) with factor 2 and more noise-free
# inputs: the thesis generates the training inputs "in the same way the input for the
# benchmarks is generated" (§3.4.1), i.e. bicubic + noise for Table 3.7 and noise-free nearest
# down-sampling for Table 3.6. One network serves both here: per patch, the degradation is
# drawn with the weights below (60% bicubic + benchmark noise, 30% nearest without noise, 10%
# bicubic without noise; net-x4 used 80/10/10 and beat bicubic on noise-free Teddy only
# narrowly). Model selection: validation MAE on bicubic + noise (Table 3.7's degradation).
# epochs: 30, as net-x4 (the CPU was shared with the Tables 3.1/3.2 run; see the card).
model:
  name: MSRCNN
  n: 5
  up: d
  residual: true
  width: 32
  local_mean: 7
factor: 2
train:
- $HOME/.cache/thesislib/renders/v1/val/00005.npz
- $HOME/.cache/thesislib/renders/v1/val/00006.npz
- $HOME/.cache/thesislib/renders/v1/val/00007.npz
- $HOME/.cache/thesislib/renders/v1/val/00008.npz
- $HOME/.cache/thesislib/renders/v1/val/00009.npz
- $HOME/.cache/thesislib/renders/v1/val/00010.npz
- $HOME/.cache/thesislib/renders/v1/val/00011.npz
- $HOME/.cache/thesislib/renders/v1/val/00012.npz
- $HOME/.cache/thesislib/renders/v1/val/00013.npz
- $HOME/.cache/thesislib/renders/v1/val/00014.npz
- $HOME/.cache/thesislib/renders/v1/val/00015.npz
- $HOME/.cache/thesislib/renders/v1/val/00016.npz
- $HOME/.cache/thesislib/renders/v1/val/00017.npz
- $HOME/.cache/thesislib/renders/v1/val/00018.npz
- $HOME/.cache/thesislib/renders/v1/val/00019.npz
- $HOME/.cache/thesislib/renders/v1/val/00020.npz
- $HOME/.cache/thesislib/renders/v1/val/00021.npz
- $HOME/.cache/thesislib/renders/v1/val/00022.npz
- $HOME/.cache/thesislib/renders/v1/val/00023.npz
- $HOME/.cache/thesislib/renders/v1/val/00024.npz
- $HOME/.cache/thesislib/renders/v1/train/00000.npz
- $HOME/.cache/thesislib/renders/v1/train/00001.npz
- $HOME/.cache/thesislib/renders/v1/train/00002.npz
- $HOME/.cache/thesislib/renders/v1/train/00003.npz
- $HOME/.cache/thesislib/renders/v1/train/00004.npz
- $HOME/.cache/thesislib/renders/v1/train/00005.npz
- $HOME/.cache/thesislib/renders/v1/train/00006.npz
- $HOME/.cache/thesislib/renders/v1/train/00007.npz
- $HOME/.cache/thesislib/renders/v1/train/00008.npz
- $HOME/.cache/thesislib/renders/v1/train/00009.npz
- $HOME/.cache/thesislib/renders/v1/train/00010.npz
val:
- $HOME/.cache/thesislib/renders/v1/val/00000.npz
- $HOME/.cache/thesislib/renders/v1/val/00001.npz
- $HOME/.cache/thesislib/renders/v1/val/00002.npz
- $HOME/.cache/thesislib/renders/v1/val/00003.npz
- $HOME/.cache/thesislib/renders/v1/val/00004.npz
loss:
  name: huber
  eps: 0.0408
lr: 0.001
batch_size: 16
epochs: 30
patches_per_map: 16
patch_size: 128
seed: 0
degradations:
- method: bicubic
  noise: benchmark
  weight: 0.6
- method: nearest
  noise: null
  weight: 0.3
- method: bicubic
  noise: null
  weight: 0.1
val_degradation:
  method: bicubic
  noise: benchmark
quantize: true
val_size: 384
val_metric: MAE
threads: 1
scaling:
  offset: 145.0
  scale: 25.0
  train_range:
  - 70.0
  - 220.0
out_dir: $HOME/.cache/thesislib/train/net-x2
