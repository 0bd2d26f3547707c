name: lerobot
description: "A LeRobot pretrained-policy folder (config.json + model.safetensors: diffusion, act, smolvla, pi0, ...), loaded by lerobot 0.6 in .venv-lerobot (scripts/setup_lerobot.sh) behind deva-bench serve on 127.0.0.1. Set path=DIR."
adapter: "deva_bench.policy.lerobot.client:LeRobotPolicy"
args:
  path: null            # the folder saved by lerobot's save_pretrained (e.g. a lerobot-train checkpoint's pretrained_model/)
  device: cpu           # torch device of the server
  python: null          # default $DEVA_LEROBOT_PYTHON or .venv-lerobot/bin/python
  cameras: null         # {feature: suite camera} for image features not named observation.images.<camera>
chunk:
  execute: 1            # lerobot's select_action runs its own action queue (n_action_steps): one action per call
