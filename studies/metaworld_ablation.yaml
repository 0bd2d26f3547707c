# The paper's ablation ladder in miniature (issue 15): tiny DeVA variants trained on the same
# scripted Meta-World demos with the same budget, evaluated on held-out seeds.
#   deva-bench study studies/metaworld_ablation.yaml --lock /tmp/deva-sim.lock [--resume]
name: metaworld_ablation
description: "Tiny DeVA ablations on 3 Meta-World MT10 tasks (CPU budget: 300 stage-1 + 800 stage-2 steps per variant)"
suite: metaworld_mt10
tasks: [drawer-close-v3, button-press-topdown-v3, window-close-v3]
max_steps: 150            # the scripted expert needs 36-89 steps on these tasks (the protocol's 500 is unaffordable here)
demos:
  policy: metaworld_expert
  seeds: [1]
  rollouts: 30            # per task; only successful episodes are kept
eval:                     # held-out: other seeds than the demos (checked)
  seeds: [0]
  rollouts: 20            # per task and row
  policy_args: {threads: 1}
train:
  config: tiny
  stage1_steps: 300       # action_only has no stage 1: its budget is the 800 stage-2 steps
  stage2_steps: 800
  batch: 4
  seed: 0
  threads: 1
reference: decoupled
variants:
  action_only:
    variant: action_only
    set: [affordance.enabled=false, depth.enabled=false]
    description: "no video expert: the action expert reads the current frame's latent patches"
  goal_image:
    variant: goal_image
    set: [affordance.enabled=false, depth.enabled=false]
    description: "the video expert predicts one goal frame (the clip's last)"
  unified:
    variant: unified
    set: [affordance.enabled=false, depth.enabled=false]
    description: "one shared backbone for video and actions (the paper's coupled counterpart)"
  decoupled:
    variant: decoupled
    set: [affordance.enabled=false, depth.enabled=false]
    description: "DeVA without physical guidance"
  decoupled_affordance:
    variant: decoupled
    set: [depth.enabled=false]
    description: "DeVA + affordance decoder"
  decoupled_both:
    variant: decoupled
    description: "DeVA + affordance + depth decoders (the paper's full model)"
baselines:
  expert:
    policy: metaworld_expert
    description: "the scripted expert that made the demos (upper bound)"
  diffusion_policy:
    policy: lerobot
    policy_args: {path: results/studies/metaworld_ablation/diffusion_policy/pretrained_model}
    description: "LeRobot Diffusion Policy (lerobot-train, CPU, 300 steps x 16, no pretrained backbone) on the same demos, exported with record --format lerobot (docs/remote.md); its 64 MB checkpoint is not committed: on a fresh clone this row reads 'not available'"
curve:
  variants: [decoupled, unified]
  steps: [200, 400]       # intermediate stage-2 checkpoints of the same training
  rollouts: 4             # per task (fewer than the final point)
guidance_figure: decoupled_both   # predicted vs target maps on a held-out demo frame + decoder losses
latency:
  n: 10
