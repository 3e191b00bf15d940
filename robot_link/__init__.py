"""The robot link contract: what a dashboard and a robot agent share, and all they share.

``protocol`` (the messages and their framing), ``addresses`` (``unix:PATH`` / ``tcp:HOST:PORT``),
``tokens`` (the shared secret's file) and ``host`` (the host health record an agent reports and a
dashboard shows for its own machine). Both sides import it; it imports neither (import-linter
contracts in pyproject.toml). docs/robot-link.md is the normative description.
"""

# The project's version (pyproject.toml reads it here): the dashboard and the agent come from one
# release, and the agent says its version without importlib.metadata (+3 MiB of email, zipfile...).
__version__ = "0.1.0"
