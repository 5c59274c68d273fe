"""``python -m quadctl``: the same as the ``quadctl`` command (see :mod:`quadctl.cli`)."""

from quadctl.cli import main

raise SystemExit(main())
