"""``python -m ipgsim ...``: the ``ipgsim`` command, where the console script is not on PATH."""

from ipgsim.cli import main

if __name__ == "__main__":
    main()
