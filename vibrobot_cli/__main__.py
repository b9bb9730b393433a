from vibrobot_cli.main import main

raise SystemExit(main())
