# MSRCNN(5,d,r) x4, second fine-tuning (issue 11): net-x4-ft (the shipped net-x4 continued for 25 epochs at a
# constant lr 3e-4 on the 80 renders, its validation MAE still falling) continued for 20 epochs on the same 80
# renders with a cosine decay of the rate, 3e-4 -> 1.5e-5 (lr_schedule, thesislib.depth.train.lr_factor);
# network, degradations, loss, scaling and validation maps unchanged.
# seed 1 (net-x4-ft: 0) so that the random patches and degradations are new draws, not a replay of the first run
# python -m thesislib.depth.train --config <this>; all steps: net-x4-ft2.sh.
model: {name: MSRCNN, n: 5, up: d, residual: true, width: 32, local_mean: 7}
factor: 4
init: data/weights/net-x4-ft.pt
train: [$HOME/.cache/thesislib/renders/v1/val/00005.npz, $HOME/.cache/thesislib/renders/v1/val/00006.npz,
  $HOME/.cache/thesislib/renders/v1/val/00007.npz, $HOME/.cache/thesislib/renders/v1/val/00008.npz,
  $HOME/.cache/thesislib/renders/v1/val/00009.npz, $HOME/.cache/thesislib/renders/v1/val/00010.npz,
  $HOME/.cache/thesislib/renders/v1/val/00011.npz, $HOME/.cache/thesislib/renders/v1/val/00012.npz,
  $HOME/.cache/thesislib/renders/v1/val/00013.npz, $HOME/.cache/thesislib/renders/v1/val/00014.npz,
  $HOME/.cache/thesislib/renders/v1/val/00015.npz, $HOME/.cache/thesislib/renders/v1/val/00016.npz,
  $HOME/.cache/thesislib/renders/v1/val/00017.npz, $HOME/.cache/thesislib/renders/v1/val/00018.npz,
  $HOME/.cache/thesislib/renders/v1/val/00019.npz, $HOME/.cache/thesislib/renders/v1/val/00020.npz,
  $HOME/.cache/thesislib/renders/v1/val/00021.npz, $HOME/.cache/thesislib/renders/v1/val/00022.npz,
  $HOME/.cache/thesislib/renders/v1/val/00023.npz, $HOME/.cache/thesislib/renders/v1/val/00024.npz,
  $HOME/.cache/thesislib/renders/v1/train/00000.npz, $HOME/.cache/thesislib/renders/v1/train/00001.npz,
  $HOME/.cache/thesislib/renders/v1/train/00002.npz, $HOME/.cache/thesislib/renders/v1/train/00003.npz,
  $HOME/.cache/thesislib/renders/v1/train/00004.npz, $HOME/.cache/thesislib/renders/v1/train/00005.npz,
  $HOME/.cache/thesislib/renders/v1/train/00006.npz, $HOME/.cache/thesislib/renders/v1/train/00007.npz,
  $HOME/.cache/thesislib/renders/v1/train/00008.npz, $HOME/.cache/thesislib/renders/v1/train/00009.npz,
  $HOME/.cache/thesislib/renders/v1/train/00010.npz, $HOME/.cache/thesislib/renders/v1/train/00011.npz,
  $HOME/.cache/thesislib/renders/v1/train/00012.npz, $HOME/.cache/thesislib/renders/v1/train/00013.npz,
  $HOME/.cache/thesislib/renders/v1/train/00014.npz, $HOME/.cache/thesislib/renders/v1/train/00015.npz,
  $HOME/.cache/thesislib/renders/v1/train/00016.npz, $HOME/.cache/thesislib/renders/v1/train/00017.npz,
  $HOME/.cache/thesislib/renders/v1/train/00018.npz, $HOME/.cache/thesislib/renders/v1/train/00019.npz,
  $HOME/.cache/thesislib/renders/v1/train/00020.npz, $HOME/.cache/thesislib/renders/v1/train/00021.npz,
  $HOME/.cache/thesislib/renders/v1/train/00022.npz, $HOME/.cache/thesislib/renders/v1/train/00023.npz,
  $HOME/.cache/thesislib/renders/v1/train/00024.npz, $HOME/.cache/thesislib/renders/v1/train/00025.npz,
  $HOME/.cache/thesislib/renders/v1/train/00026.npz, $HOME/.cache/thesislib/renders/v1/train/00027.npz,
  $HOME/.cache/thesislib/renders/v1/train/00028.npz, $HOME/.cache/thesislib/renders/v1/train/00029.npz,
  $HOME/.cache/thesislib/renders/v1/train/00030.npz, $HOME/.cache/thesislib/renders/v1/train/00031.npz,
  $HOME/.cache/thesislib/renders/v1/train/00032.npz, $HOME/.cache/thesislib/renders/v1/train/00033.npz,
  $HOME/.cache/thesislib/renders/v1/train/00034.npz, $HOME/.cache/thesislib/renders/v1/train/00035.npz,
  $HOME/.cache/thesislib/renders/v1/train/00036.npz, $HOME/.cache/thesislib/renders/v1/train/00037.npz,
  $HOME/.cache/thesislib/renders/v1/train/00038.npz, $HOME/.cache/thesislib/renders/v1/train/00039.npz,
  $HOME/.cache/thesislib/renders/v1/train/00040.npz, $HOME/.cache/thesislib/renders/v1/train/00041.npz,
  $HOME/.cache/thesislib/renders/v1/train/00042.npz, $HOME/.cache/thesislib/renders/v1/train/00043.npz,
  $HOME/.cache/thesislib/renders/v1/train/00044.npz, $HOME/.cache/thesislib/renders/v1/train/00045.npz,
  $HOME/.cache/thesislib/renders/v1/train/00046.npz, $HOME/.cache/thesislib/renders/v1/train/00047.npz,
  $HOME/.cache/thesislib/renders/v1/train/00048.npz, $HOME/.cache/thesislib/renders/v1/train/00049.npz,
  $HOME/.cache/thesislib/renders/v1/train/00050.npz, $HOME/.cache/thesislib/renders/v1/train/00051.npz,
  $HOME/.cache/thesislib/renders/v1/train/00052.npz, $HOME/.cache/thesislib/renders/v1/train/00053.npz,
  $HOME/.cache/thesislib/renders/v1/train/00054.npz, $HOME/.cache/thesislib/renders/v1/train/00055.npz,
  $HOME/.cache/thesislib/renders/v1/train/00056.npz, $HOME/.cache/thesislib/renders/v1/train/00057.npz,
  $HOME/.cache/thesislib/renders/v1/train/00058.npz, $HOME/.cache/thesislib/renders/v1/train/00059.npz]
val: [$HOME/.cache/thesislib/renders/v1/val/00000.npz, $HOME/.cache/thesislib/renders/v1/val/00001.npz,
  $HOME/.cache/thesislib/renders/v1/val/00002.npz, $HOME/.cache/thesislib/renders/v1/val/00003.npz,
  $HOME/.cache/thesislib/renders/v1/val/00004.npz]
loss: {name: huber, eps: 0.0408}
lr: 0.0003
batch_size: 16
epochs: 20
lr_schedule: {name: cosine, epochs: 20, min_factor: 0.05}
patches_per_map: 16
patch_size: 128
seed: 1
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
out_dir: $HOME/.cache/thesislib/train/net-x4-ft2
