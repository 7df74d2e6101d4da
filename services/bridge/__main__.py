"""`python -m services.bridge`."""

from services.bridge.service import main

raise SystemExit(main())
