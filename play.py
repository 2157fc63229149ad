"""Play a checkpoint on a scripted command trajectory and record USD / PNG (see duetwarp/record.py)."""

from duetwarp.record import main

if __name__ == "__main__":
    raise SystemExit(main())
