"""``python -m meshshade`` runs the command line."""

from meshshade_cli.main import entry

if __name__ == "__main__":
    entry()
