"""Generated robot files (MJCF, JSON specs) and their generator; see README.md here."""
