from savgs.cli import main

raise SystemExit(main())
