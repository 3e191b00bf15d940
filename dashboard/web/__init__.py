"""The web layer: REST conventions, errors, security headers, realtime, shell routes."""
