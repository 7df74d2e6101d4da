"""`python -m services.follower`."""

from services.follower.service import main

raise SystemExit(main())
