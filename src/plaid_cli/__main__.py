"""``python -m plaid_cli``: the ``plaid`` command line (the same as the ``plaid`` script)."""

from .cli import main

if __name__ == "__main__":
    main()
