"""Console scripts: thin ``main()`` functions that wire arguments to library code."""
