"""``python -m rig.docs``: write the generated documentation (see rig.docs)."""

from rig.docs import main

raise SystemExit(main())
