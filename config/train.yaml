# Training of the trajectory diffusion model (difftraj_ros.diffusion.training.TrainConfig).
architecture: unet1d          # unet1d (temporal Conv1d U-Net) or unet2d (the paper's Table 4 conv2d U-Net)
parameterization: energy      # energy: eps = grad_x E; eps: direct eps-prediction (2x faster; composes by
                              # negation too, not by mixture/MALA/HMC; or distill one: difftraj distill)
widths: [32, 64, 64]          # channels per U-Net level (unet1d: at most 3 levels for K = 20)
time_dim: 64                  # sinusoidal time-embedding width
diffusion_steps: 1000         # T of the cosine schedule (s = 0.008)
batch_size: 64
steps: 20000                  # optimizer steps (0.14 s each on a quiet 2-core CPU, 1 thread; 0.15-0.8 s shared)
learning_rate: 1.0e-3         # Adam peak learning rate
warmup_steps: 200             # linear warm-up, then cosine decay ...
final_lr_fraction: 0.05       # ... to this fraction of the peak
grad_clip: 1.0                # gradient-norm clip
ema_decay: 0.998              # EMA of the weights (the EMA weights are shipped)
validation_fraction: 0.05     # share of the dataset held out for the validation loss
validation_every: 250         # steps between validation losses
checkpoint_every: 250         # steps between checkpoints (OUT and OUT.state.pt)
seed: 0
threads: 1                    # torch CPU threads (0: torch default); 2 threads spin-wait on a shared CPU:
                              # measured 7-15 s per step instead of 0.6-0.85 s with 1 (load ~8)
conditioned: true             # condition on the problem's parameters (FiLM; diffusion/conditioning.py)
condition_dropout: 0.1        # share of batch entries trained unconditionally (classifier-free guidance)
site_dropout: 0.2             # of the rest, share with the landing site hidden (the planner's free site)
scaling: per_channel          # per_channel (pooled over nodes) or per_node (diffusion/scaler.py; measured: README)
inpaint_fraction: 0.0         # share of entries shown node 0 and the touchdown clean (out of the loss)
basis_points: []              # spline control points of r, v, q, w, m (empty: none; needs parameterization v)
basis_degree: 3               # degree of that spline basis
t_max: schedule               # training steps up to T - 1 (schedule) or the sampling start (sampling)
