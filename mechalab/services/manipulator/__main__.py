from mechalab.services.manipulator.node import agent_main

raise SystemExit(agent_main())
