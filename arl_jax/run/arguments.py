"""The commands' argument parser: a bad flag is one line and exit 2, as bad config is."""

from __future__ import annotations

import argparse
import sys


class ArgumentParser(argparse.ArgumentParser):
    """argparse's parser, its errors one line (``error: ...``) without the usage block; ``--help``
    still prints it."""

    def error(self, message: str):
        print(f"error: {message} (--help lists every flag)", file=sys.stderr)
        raise SystemExit(2)
