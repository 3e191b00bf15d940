"""Accounts, roles and permissions, sessions, API tokens, setup and embed links, audit log."""
