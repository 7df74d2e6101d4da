"""`python -m services.simulator`."""

from services.simulator.service import main

raise SystemExit(main())
