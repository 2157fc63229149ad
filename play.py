"""Play a checkpoint on a scripted command trajectory and record USD / PNG (see duetwarp/playback/record.py)."""

from duetwarp.playback.record import main

if __name__ == "__main__":
    raise SystemExit(main())
