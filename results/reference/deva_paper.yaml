# Numbers reported in the DeVA paper, for DeVA and the baselines it compares against, transcribed
# from the paper's LaTeX source (../shared/reference/deva_paper.tex; tests/test_reference.py checks
# every table row and every quoted number against it). Nothing is computed or estimated here:
# a value the paper does not report is null.
#
# Format (read by deva_bench/report/reference.py): values in percent (the real-world table's
# fractions are ×100: 0.88 -> 88.0), null = not reported; table keys and columns match
# `deva-bench report`'s tables. Per row: `method` (the paper's name, with its math written out:
# $\pi_0$ -> pi0, $\pi_{0.5}$ -> pi0.5; the paper's "Ours" is "DeVA (ours)"), `source`, `values`,
# optionally `text` (non-numeric cells, e.g. demos per task), `family` (the table's group header),
# `quote` (for numbers read from the prose: the sentence fragment that holds them).
# Per table: `source` (where it is in the paper), `tex_caption` (the caption printed right after
# the table's tabular in the .tex, used by the test to find it), `protocol` (the paper's words on
# how it was measured).
source: "Zhang et al., DeVA: Decoupled Video-Action Model with physical guidance for robot policy learning (CoRL 2026 preprint), LaTeX source"
paper:
  title: "DeVA: Decoupled Video-Action Model with physical guidance for robot policy learning"
  authors: [Mengqi Zhang, Sahil Khose, Simar Kareer, Yuchen Song, Unnat Jain, Judy Hoffman]
  project_page: https://deva-model.github.io/
  model_card: https://huggingface.co/mengqz9/DeVA
  code: https://github.com/Mq-Zhang1/deva
  checkpoints: [libero_guidance.pt, robocasa_base.pt, robocasa_guidance.pt, yam_base.pt, yam_guidance.pt]
tables:
  libero:
    source: "DeVA paper, Fig. fig:libero_results (a) 'LIBERO benchmark comparison'"
    tex_caption: "(a) LIBERO benchmark comparison."
    protocol: "four standard suites (40 tasks), every task over 50 rollouts using three seeds"
    columns: [Spatial, Object, Goal, Long, Short-Avg, Avg]
    rows:
      - {method: "Diffusion Policy", values: {Spatial: 78.3, Object: 92.5, Goal: 68.3, Long: 50.5, Short-Avg: 79.7, Avg: 72.4}}
      - {method: "pi0-fast", values: {Spatial: 96.4, Object: 96.8, Goal: 88.6, Long: 60.2, Short-Avg: 93.9, Avg: 85.5}}
      - {method: "pi0.5", values: {Spatial: 98.8, Object: 98.2, Goal: 98.0, Long: 92.4, Short-Avg: 98.3, Avg: 96.9}}
      - {method: "OpenVLA-OFT", values: {Spatial: 97.6, Object: 98.4, Goal: 97.9, Long: 94.5, Short-Avg: 98.0, Avg: 97.1}}
      - {method: "CogVLA", values: {Spatial: 98.6, Object: 98.8, Goal: 96.6, Long: 95.4, Short-Avg: 98.0, Avg: 97.4}}
      - {method: "UVA", family: video-action, values: {Spatial: null, Object: null, Goal: null, Long: 90.0, Short-Avg: null, Avg: null}}
      - {method: "UWM", family: video-action, values: {Spatial: null, Object: null, Goal: null, Long: 79.0, Short-Avg: null, Avg: null}}
      - {method: "ViPRA", family: video-action, values: {Spatial: null, Object: null, Goal: null, Long: 79.0, Short-Avg: null, Avg: null}}
      - {method: "Mimic-Video", family: video-action, values: {Spatial: 94.2, Object: 96.8, Goal: 90.6, Long: null, Short-Avg: 93.9, Avg: null}}
      - {method: "Cosmos-Policy", family: video-action, values: {Spatial: 98.1, Object: 100.0, Goal: 98.2, Long: 97.6, Short-Avg: 98.8, Avg: 98.5}}
      - {method: "DiT4DiT", family: video-action, values: {Spatial: 98.4, Object: 99.6, Goal: 98.6, Long: 97.6, Short-Avg: 98.9, Avg: 98.6}}
      - {method: "DeVA (ours)", family: video-action, values: {Spatial: 99.2, Object: 99.6, Goal: 98.8, Long: 98.4, Short-Avg: 99.2, Avg: 99.0}}
  libero_plus:
    # The paper's LIBERO-Plus table has one column, "Avg." (shown as Total); it reports no per-axis
    # numbers, so every axis column is null.
    source: "DeVA paper, Fig. fig:libero_results (b) 'LIBERO-Plus'"
    tex_caption: "(b) LIBERO-Plus."
    tex_columns: [Total]
    protocol: "10,030 variants of the LIBERO tasks (seven perturbation dimensions), one rollout per variant (official protocol)"
    columns: [Camera, Robot, Language, Light, Background, Noise, Layout, Total]
    rows:
      - {method: "OpenVLA", values: {Total: 15.6}}
      - {method: "WorldVLA", values: {Total: 25.0}}
      - {method: "NORA", values: {Total: 39.0}}
      - {method: "UniVLA", values: {Total: 42.9}}
      - {method: "pi0", values: {Total: 53.6}}
      - {method: "OpenVLA-OFT_w", values: {Total: 55.8}}
      - {method: "pi0-fast", values: {Total: 61.6}}
      - {method: "OpenVLA-OFT_m", values: {Total: 67.9}}
      - {method: "RIPT-VLA", values: {Total: 68.4}}
      - {method: "OpenVLA-OFT", values: {Total: 69.6}}
      - {method: "DeVA (ours)", values: {Total: 80.8}}
  robocasa:
    source: "DeVA paper, Table tab:robocasa 'RoboCasa benchmark comparison'"
    tex_caption: "RoboCasa benchmark comparison."
    tex_columns: ["Demos / task", Average]
    protocol: "24 kitchen tasks, 50 evaluation rollouts for three seeds per task (3,600 rollouts)"
    columns: [Average]
    rows:
      - {method: "GR00T-N1", text: {Demos / task: "300"}, values: {Average: 49.6}}
      - {method: "DP-VLA", text: {Demos / task: "3000"}, values: {Average: 57.3}}
      - {method: "GR00T-N1 + DreamGen", text: {Demos / task: "300 (+10K syn.)"}, values: {Average: 57.6}}
      - {method: "GR00T-N1 + DUST", text: {Demos / task: "300"}, values: {Average: 58.5}}
      - {method: "pi0", text: {Demos / task: "300"}, values: {Average: 62.5}}
      - {method: "GR00T-N1.5", text: {Demos / task: "300"}, values: {Average: 64.1}}
      - {method: "FLARE", text: {Demos / task: "300"}, values: {Average: 66.4}}
      - {method: "GR00T-N1.5 + HAMLET", text: {Demos / task: "300"}, values: {Average: 66.4}}
      - {method: "Video Policy", family: video-action, text: {Demos / task: "300"}, values: {Average: 66.0}}
      - {method: "UVA", family: video-action, text: {Demos / task: "50"}, values: {Average: 50.0}}
      - {method: "UWM", family: video-action, text: {Demos / task: "1000"}, values: {Average: 60.8}}
      - {method: "Cosmos-Policy", family: video-action, text: {Demos / task: "50"}, values: {Average: 67.1}}
      - {method: "DeVA (ours)", family: video-action, text: {Demos / task: "50"}, values: {Average: 72.0}}
  yam:
    # Real robot (two I2RT YAM arms), not this project's simulated `yam` suite. The paper labels
    # the table "Success Rate" and reports fractions (×100 here). Note: with 10 trials per task a
    # success rate would be a multiple of 10%; 0.88, 0.45, 0.23, 0.68 are not, so these may be mean
    # stage-completion credits (the paper's appendix defines such a score) — the paper does not say.
    source: "DeVA paper, Appendix, Table tab:sub_real_robot 'Real-world deployment comparison'"
    tex_caption: "Real-world deployment comparison."
    tex_scale: 0.01
    protocol: "I2RT YAM bimanual platform; 30 expert demonstrations per task, multi-task fine-tuning for 40K steps; 10 trials per method and task"
    columns: [Handover Marker, Lift Pot, Pick Up Bottles, Average]
    rows:
      - {method: "GR00T-n1.6", values: {Handover Marker: 88.0, Lift Pot: 45.0, Pick Up Bottles: 10.0, Average: 48.0}}
      - {method: "pi0.5", values: {Handover Marker: 70.0, Lift Pot: 55.0, Pick Up Bottles: 75.0, Average: 67.0}}
      - {method: "Cosmos-Policy", values: {Handover Marker: 45.0, Lift Pot: 23.0, Pick Up Bottles: 35.0, Average: 34.0}}
      - {method: "DeVA (ours)", values: {Handover Marker: 90.0, Lift Pot: 68.0, Pick Up Bottles: 65.0, Average: 74.0}}
  ablation_backbone:
    source: "DeVA paper, Section 'Ablation' (Fig. fig:ablation (a) 'Backbone Design'); RoboCasa, ~55K-step checkpoints"
    columns: [Success]
    rows:
      - {method: "Action-only model", values: {Success: 19.8}, quote: "goal-image prediction improves the success rate from 19.8\\% to 25.8\\% over the action-only model"}
      - {method: "+ goal-image prediction", values: {Success: 25.8}, quote: "goal-image prediction improves the success rate from 19.8\\% to 25.8\\% over the action-only model"}
      - {method: "+ future-video prediction", values: {Success: 36.8}, quote: "future-video prediction further increases it to 36.8\\%"}
      - {method: "+ decoupled architecture with multi-level feature transfer", values: {Success: 66.0}, quote: "multi-level feature transfer raises performance to 66.0\\%"}
  ablation_guidance:
    # The text says affordance and relative-depth guidance each improve the base model, but gives
    # the number only for both together.
    source: "DeVA paper, Section 'Ablation' (Fig. fig:ablation (b) 'Physical Guidance'); RoboCasa, ~55K-step checkpoints"
    columns: [Success]
    rows:
      - {method: "Base + affordance", values: {Success: null}}
      - {method: "Base + relative depth", values: {Success: null}}
      - {method: "Base + affordance + relative depth", values: {Success: 72.0}, quote: "Combining both cues achieves the highest success rate of 72.0\\%"}
  ablation_interaction:
    source: "DeVA paper, Appendix, Table sup_table:ablate_attention (video-to-action interaction mechanisms, RoboCasa)"
    tex_caption: "Ablation of video-to-action interaction mechanisms on RoboCasa."
    columns: [Success]
    rows:
      - {method: "Decoupled Branches with direct self-attention in action head", values: {Success: 66.79}}
      - {method: "Decoupled Branches with direct cross-attention", values: {Success: 66.50}}
      - {method: "Decoupled Branches with specific layers for each cross attention", values: {Success: 63.75}}
      - {method: "Decoupled Branches with aggregated attention before cross attention", values: {Success: 62.75}}
  ablation_conditioning:
    source: "DeVA paper, Appendix, Table sup_table:ablate_cond (conditioning sources of the action expert, RoboCasa, base model)"
    tex_caption: "Ablation of conditioning sources for the action expert on RoboCasa."
    columns: [Success]
    rows:
      - {method: "Decoupled Branches (T5 + Initial Observation + Video for Action)", values: {Success: 66.75}}
      - {method: "Decoupled Branches (Only T5 + Video for Action)", values: {Success: 66.50}}
  ablation_denoising_step:
    source: "DeVA paper, Appendix, Table sup_table:ablate_step_cond (video denoising-step conditioning, RoboCasa, 30K-step checkpoints)"
    tex_caption: "Ablation of video denoising-step conditioning on RoboCasa."
    columns: [Success]
    rows:
      - {method: "Final denoising step", values: {Success: 49.6}}
      - {method: "Final denoising step + frozen video backbone", values: {Success: 22.4}}
      - {method: "Multi-step denoising features", values: {Success: 53.2}}
  convergence:
    # "approximately", read off Fig. fig:converge (b); the paper gives no exact values.
    source: "DeVA paper, Section 'Learning and Data Efficiency' (Fig. fig:converge (b) 'Decoupled vs. Coupled convergence'); RoboCasa, at ~40-50K steps"
    columns: [Success]
    rows:
      - {method: "DeVA (base)", values: {Success: 66.0}, quote: "the base and physically guided variants achieve success rates of approximately 66\\% and 71\\%"}
      - {method: "DeVA (w/ physical guidance)", values: {Success: 71.0}, quote: "the base and physically guided variants achieve success rates of approximately 66\\% and 71\\%"}
      - {method: "Unified (coupled) backbone", values: {Success: 34.0}, quote: "compared with 34\\% for the unified counterpart"}
  data_efficiency:
    # "approximately", read off Fig. fig:converge (a); only the full-budget values are in the text.
    source: "DeVA paper, Section 'Learning and Data Efficiency' (Fig. fig:converge (a) 'Data percentage convergence'); RoboCasa, full data budget"
    columns: [Success]
    rows:
      - {method: "DeVA (base)", values: {Success: 66.0}, quote: "reaches approximately 66\\%"}
      - {method: "pi0.5", values: {Success: 48.0}, quote: "compared with 48\\% for"}
      - {method: "GR00T-N1.6", values: {Success: 29.0}, quote: "29\\% for GR00T-N1.6"}
  training_efficiency:
    source: "DeVA paper, Section 'Learning and Data Efficiency' (Fig. fig:converge (c) 'Training efficiency')"
    unit: "x fewer training examples than Cosmos-Policy"
    columns: [Fewer examples]
    rows:
      - {method: "DeVA vs Cosmos-Policy", values: {Fewer examples: 20}, quote: "processes up to 20× fewer training examples than Cosmos-Policy"}
  real_world_text:
    # The main text's summary of the real-world table (same numbers as tab:sub_real_robot's Average).
    source: "DeVA paper, Section 'Real-World Deployment'"
    columns: [Average]
    rows:
      - {method: "DeVA (ours)", values: {Average: 74.0}, quote: "achieves an average success rate of 74\\%"}
      - {method: "GR00T-N1.6", values: {Average: 48.0}, quote: "compared with 48\\% for GR00T-N1.6"}
      - {method: "Cosmos Policy", values: {Average: 34.0}, quote: "34\\% for Cosmos Policy"}
