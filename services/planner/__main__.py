"""`python -m services.planner`."""

from services.planner.service import main

raise SystemExit(main())
