from mechalab.services.robot_agent.node import main

raise SystemExit(main())
