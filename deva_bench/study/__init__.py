"""``deva-bench study STUDY.yaml``: an ablation study declared as data.

Demos recorded with a scripted expert (``record``), every variant trained with the same budget
(``train_stage``), each checkpoint evaluated on held-out seeds (``run``), one table written
(success with Wilson intervals, paired comparison against the reference row via ``compare``,
training time, latency per chunk) plus a convergence plot. Modules: ``spec`` (the YAML, validated
before anything is written), ``steps`` (each resumable step), ``table`` (the table and plot),
``study`` (the order of the steps). Format: docs/deva.md, section "Study".
"""
