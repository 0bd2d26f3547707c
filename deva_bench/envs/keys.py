"""Named info keys every deva-bench suite env may set; the episode loop (runner/episode) is the one
place that turns them into an episode record. Import these instead of spelling the strings."""
from __future__ import annotations

SUCCESS = "success"                  # bool, every step: the task is solved now
SCORE = "score"                      # float in [0, 1], rubric-scored envs: partial credit so far
STAGE = "stage"                      # str, rubric-scored envs: most advanced stage reached so far
EPISODE_METRICS = "episode_metrics"  # dict, any step: per-episode metrics (e.g. LIBERO goal credit)
EPISODE_EXTRA = "episode_extra"      # dict, reset info: what this episode was (placement, perturbation)

__all__ = ["SUCCESS", "SCORE", "STAGE", "EPISODE_METRICS", "EPISODE_EXTRA"]
