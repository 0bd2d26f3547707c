"""``deva-bench``: one thin sub-command per verb, each in ``deva_bench/commands/<verb>.py``.

The parser is built in :mod:`deva_bench.commands.parser` (every argument definition lives under
``commands/``). Errors derived from DevaError print one line (``deva-bench: error: ...``) and exit
with their code (2 for bad input).
"""
from __future__ import annotations

import sys

from deva_bench.commands.parser import build_parser
from deva_bench.errors import DevaError

__all__ = ["build_parser", "main"]


def main(argv: list[str] | None = None) -> int:
    """Parse ``argv`` and run the verb; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._main(args) or 0)
    except DevaError as e:
        print(f"deva-bench: error: {e}", file=sys.stderr)
        return e.exit_code
    except KeyboardInterrupt:
        print("deva-bench: interrupted; finished episodes are saved (resume with --resume RUN)", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
