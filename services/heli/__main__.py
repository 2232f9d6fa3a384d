from services.heli.node import main

raise SystemExit(main())
