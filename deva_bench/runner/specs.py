"""Check a policy's declared needs against a suite before anything runs."""
from __future__ import annotations

from deva_bench.errors import UsageError
from deva_bench.policy.base import PolicySpec
from deva_bench.protocol import SuiteProtocol


def check_policy_against_suite(spec: PolicySpec, protocol: SuiteProtocol, policy_name: str) -> None:
    """Raise UsageError naming the mismatch (action dim, cameras, image size, state dim). The image
    size is compared only where the policy declares one and the suite renders cameras."""
    where = f"policy {policy_name!r} vs suite {protocol.name!r}"
    if spec.action_dim != protocol.action_dim:
        raise UsageError(f"{where}: policy outputs {spec.action_dim}-dim actions, suite takes {protocol.action_dim}")
    missing = [c for c in spec.cameras if c not in protocol.cameras]
    if missing:
        raise UsageError(f"{where}: policy needs camera(s) {missing}, suite renders {list(protocol.cameras)}")
    if spec.image_size is not None and protocol.cameras and tuple(spec.image_size) != tuple(protocol.resolution):
        (h, w), (sh, sw) = spec.image_size, protocol.resolution
        raise UsageError(f"{where}: policy expects {h}x{w} images, suite renders {sh}x{sw}")
    layout = protocol.options.get("state_layout")
    if spec.state_dim is not None and layout is not None and spec.state_dim != len(layout):
        raise UsageError(f"{where}: policy expects a {spec.state_dim}-dim state, suite gives {len(layout)}")
