"""agentic."""
