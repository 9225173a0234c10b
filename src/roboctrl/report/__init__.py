"""Reports: the tour (HTML and Markdown, figures embedded) and worked solutions."""
