"""What every command line of the project shares: errors are one line, never a traceback."""
from __future__ import annotations

import sys


def run_command(args) -> int:
    """Run ``args.run(args)``; expected failures print ``error: ...`` and return 2."""
    try:
        return args.run(args)
    except (ValueError, OSError, RuntimeError) as error:  # FileNotFoundError is an OSError
        print(f"error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
