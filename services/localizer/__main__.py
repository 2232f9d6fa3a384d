from services.localizer.node import main

raise SystemExit(main())
