from mechalab.services.pkm.node import main

raise SystemExit(main())
