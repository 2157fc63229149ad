"""Play a checkpoint on a scripted command trajectory and record USD / PNG (duetwarp/playback/play_cli.py;
--viewer viser: the live browser viewer)."""

from duetwarp.playback.play_cli import main

if __name__ == "__main__":
    raise SystemExit(main())
