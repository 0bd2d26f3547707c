"""DeVA (Decoupled Video-Action model) in PyTorch.

Modules: ``config`` (tiny / paper configurations, no torch), ``layers`` (attention, adaLN, MLP),
``tokenizer`` and ``text`` (pluggable VAE and text encoder), ``video_dit`` (EDM video expert),
``action_dit`` (flow-matching action expert with bridge tokens), ``dpt`` (affordance / depth
decoders), ``model`` (the assembled DevaModel: losses, fusion, joint sampling), ``losses``,
``normalize`` (action normalisation, numpy), ``data`` (npz episodes, numpy), ``checkpoint``
(safetensors + JSON config), ``train`` (two-stage training: ``train_stage``; its pieces
``train_setup``, ``sampler``, ``train_loop``, ``train_state``, ``train_history``, ``heldout``,
``train_eval``), ``params`` (parameter counts).
Importing this package imports nothing heavy; the submodules import torch.
"""
