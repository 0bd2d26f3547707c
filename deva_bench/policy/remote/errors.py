"""Errors of the remote-policy client and server (all DevaError: one line, episode recorded as error)."""
from deva_bench.errors import DevaError


class RemotePolicyError(DevaError):
    """The remote policy could not give a valid action: unreachable after retries, rejected the
    request, timed out, or replied with something that is not a valid action chunk."""


class FrameError(RemotePolicyError):
    """A websocket frame that is not a valid msgpack-numpy message (or breaks a limit)."""


class FrameTooBig(FrameError):
    """A frame over one of the server's limits (its size, a container's length, the number of entries)."""
