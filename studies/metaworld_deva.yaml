# The shipped checkpoint (policies/deva_metaworld.yaml): full tiny DeVA (affordance + depth) with a
# longer budget than the ablation study, on the same demos, tasks and held-out seeds.
#   deva-bench study studies/metaworld_deva.yaml --lock /tmp/deva-sim.lock [--resume]
name: metaworld_deva
description: "Tiny DeVA for the shipped checkpoint: 30 demos per task, 600 stage-1 + 3000 stage-2 steps"
suite: metaworld_mt10
tasks: [drawer-close-v3, button-press-topdown-v3, window-close-v3]
max_steps: 150
demos:                    # metaworld_ablation's record, read in place (checked: the same policy, seeds, rollouts, tasks, cap)
  from: metaworld_ablation
  policy: metaworld_expert
  seeds: [1]
  rollouts: 30            # per task
eval:
  seeds: [0]
  rollouts: 20
  policy_args: {threads: 1}
train:
  config: tiny
  stage1_steps: 600
  stage2_steps: 3000
  batch: 4
  seed: 0
  threads: 1
  save_every: 200
reference: decoupled_both
variants:
  decoupled_both:
    variant: decoupled
    description: "DeVA + affordance + depth decoders (the paper's full model)"
  action_only:
    variant: action_only
    set: [affordance.enabled=false, depth.enabled=false]
    description: "no video expert, the same stage-2 budget"
guidance_figure: decoupled_both
latency:
  n: 10
