"""`python -m fc`: the FC process (fc/process.py)."""

from fc.process import main

if __name__ == "__main__":
    raise SystemExit(main())
