name: lerobot_local
description: "A LeRobot pretrained-policy folder run in this process by lerobot itself (needs torch + lerobot: the server half of --policy lerobot, e.g. .venv-lerobot/bin/deva-bench serve --policy lerobot_local --policy-arg path=DIR)."
adapter: "deva_bench.policy.lerobot.server:LeRobotLocalPolicy"
args:
  path: null
  device: cpu
  cameras: null
chunk:
  execute: 1
