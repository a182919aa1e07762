from hapto_sim.cli import main

raise SystemExit(main())
