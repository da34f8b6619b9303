"""``python -m h2plant``: the same command line as the ``h2plant`` script."""

from h2plant.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
