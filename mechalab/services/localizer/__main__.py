from mechalab.services.localizer.node import main

raise SystemExit(main())
