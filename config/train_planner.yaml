# Training of the planner's forward-only model on a free-site dataset (difftraj train data/free_site
# --config config/train_planner.yaml --out difftraj_ros/models/planner.pt; `make planner-model` regenerates its
# data too). Fields as config/train.yaml.
architecture: mlp             # residual MLP on the flattened trajectory: 16 samples in ~1-2 ms on one thread
parameterization: v           # v-prediction, v-matching loss of the spline-projected estimate (diffusion/model.py)
widths: [256, 256, 256, 256]  # four residual blocks of width 256
time_dim: 64
diffusion_steps: 1000
batch_size: 256
steps: 15000
learning_rate: 1.0e-3
warmup_steps: 500
final_lr_fraction: 0.02
grad_clip: 1.0
ema_decay: 0.999
validation_fraction: 0.05
validation_every: 500
checkpoint_every: 500
seed: 0
threads: 1
conditioned: true
condition_dropout: 0.05       # a little unconditional training (classifier-free guidance stays possible)
site_dropout: 0.0             # unused on a free-site dataset: its solves say whether the site is shown
scaling: per_channel          # a spline basis needs it (per-node scaling would bend the splines)
inpaint_fraction: 0.5         # half the entries show node 0 and the touchdown clean, as the planner's sampler
basis_points: [6, 10, 12, 12, 6]   # cubic-spline control points of r, v, q, w, m (diffusion/basis.py); thrust free
basis_degree: 3
t_max: sampling               # train only the steps a sampler visits
