"""``python -m runner`` is the ``tt3000`` command."""

from runner.cli import main

raise SystemExit(main())
