name: scripted
description: "The suite's own scripted expert (Meta-World: metaworld_expert; yam: yam_expert, the full plan). Incomplete yam experts: yam_expert_<variant>."
experts:                 # simulator -> policy; other suites have no scripted expert (a one-line error)
  metaworld: metaworld_expert
  yam: yam_expert
