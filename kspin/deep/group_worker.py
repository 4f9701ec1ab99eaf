"""``python -m kspin.deep.group_worker GROUP_DIR``: the process of one seed group
(``kspin/deep/seed_groups.py``): a new run from its ``group_config.json``, else resumed. It
dies with the parent that started it."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from kspin.deep.checkpoint import CONFIG
from kspin.deep.processes import die_with_parent
from kspin.deep.registry import config_from_dict
from kspin.deep.run import train
from kspin.deep.seed_groups import GROUP_CONFIG, PARENT_ENV


def main(gdir: Path) -> None:
    """Train the group in ``gdir``."""
    die_with_parent(PARENT_ENV, "seed group")
    if (gdir / CONFIG).exists():
        train(resume=gdir, quiet=True)
    else:
        train(config_from_dict(json.loads((gdir / GROUP_CONFIG).read_text())), quiet=True)


if __name__ == "__main__":
    main(Path(sys.argv[1]))
