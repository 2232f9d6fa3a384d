from mechalab.services.heli.node import main

raise SystemExit(main())
