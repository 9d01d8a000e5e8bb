"""``python -m policyllm``: the same typer app as the ``policyllm`` command."""

from .cli import main

if __name__ == "__main__":
    main()
