"""`python -m services.perception`."""

from services.perception.service import main

raise SystemExit(main())
