"""``python -m lawn_swipt`` is ``lawn-swipt``."""

from lawn_swipt.cli import console_main

if __name__ == "__main__":
    console_main()
