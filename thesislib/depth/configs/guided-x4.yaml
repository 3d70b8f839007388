# Guided Inverse Net(3) x4 (thesis §3.4.6, Fig. 3.19b, Table 3.9/3.10 "Net*"), the shipped guided-x4
# (python -m thesislib.depth.guided train --config <this>; all steps: guided-x4.sh).
# Depth part = the shipped net-x4 (MSRCNN(5, d, r), width 32), FROZEN (lr_net: 0): the guided
# network starts exactly at the Net (zero fusion convolutions, from_unguided) and only the guidance
# network (3 convolutions of 16 maps per resolution, max pooling between them), the fusion
# convolutions into every stage and the guide's part of the last convolution train. So whatever
# changes against the Net is what the guide adds, not more training of the Net.
# Reduced from the thesis (which trained the guided networks from scratch with 64 maps on 750
# renders on a GPU): guide width 16, fine-tuning only the guide parts, 80 training renders
# (guided-x4-data.yaml: the Net's 31 + 49), 4 random 128^2 patches per map per epoch, batch 8
# (40 steps per epoch), Adam lr 1e-3 (the thesis gives none); the Net's degradations (80 % benchmark
# noise, 10 % noise-free bicubic, 10 % nearest) and Huber loss; validation on 384^2 centre crops of
# the Net's 5 validation maps (lowest MAE selects the epoch; epoch 0 = the Net).
# epochs: an upper bound; every random draw is a function of (seed, epoch, index), so
# "epochs: <epochs run>" reproduces a stopped run exactly.
base: thesislib/depth/configs/guided-x4-data.yaml
init: net-x4
model:
  name: GuidedInverseNet
  n_guide: 3
  guide_width: 16
lr_net: 0
lr_new: 0.001
batch_size: 8
epochs: 45
patches_per_map: 4
patch_size: 128
val_size: 384
seed: 0
threads: 1
out_dir: $HOME/.cache/thesislib/train/guided-x4
