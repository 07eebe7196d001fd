"""Operator command-line tools. Nothing imports these modules except the entry points."""
