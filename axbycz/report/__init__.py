"""What a person reads of a result: text reports (``text_report``) and plots (``plots``,
the ``plot`` extra: matplotlib).  Library calls never print; the CLI and users call these."""
