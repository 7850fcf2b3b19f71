"""The help formatter of every sonarhil parser, alone in its module: `sonarhil --help` needs it
and nothing of `sonarhil.options` (which reads its bounds from the file models in
`emulators.config`, msgspec and all)."""

from __future__ import annotations

import argparse


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Descriptions and epilogs as written (paragraphs, example blocks); options in a wider column."""

    def __init__(self, prog: str) -> None:
        super().__init__(prog, max_help_position=30, width=100)
