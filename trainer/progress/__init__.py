"""Progress: the progress store (SQLite) and the pages made from it (session reports,
progress pages, the instructor's dashboard, their charts)."""
