"""The CMS: packages (folders with a manifest and optional pluggy hooks) and their registry."""
