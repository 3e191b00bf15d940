"""The robot link contract: what a dashboard and a robot agent share, and all they share.

``protocol`` (the messages and their framing), ``addresses`` (``unix:PATH`` / ``tcp:HOST:PORT``),
``tokens`` (the shared secret's file) and ``host`` (the host health record an agent reports and a
dashboard shows for its own machine). Both sides import it; it imports neither (import-linter
contracts in pyproject.toml). docs/robot-link.md is the normative description.
"""
