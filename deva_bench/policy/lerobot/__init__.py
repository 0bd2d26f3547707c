"""LeRobot policies (lerobot 0.6.x) served from their own Python 3.12 venv (scripts/setup_lerobot.sh).

:mod:`.features` reads a pretrained-policy folder's ``config.json`` (plain JSON, no lerobot);
:mod:`.client` is ``--policy lerobot`` (starts ``deva-bench serve`` in ``.venv-lerobot``);
:mod:`.server` is ``--policy lerobot_local``, the policy that server runs (imports torch and lerobot).
"""
