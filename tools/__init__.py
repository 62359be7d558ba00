"""Lent-device plumbing: run stages on a GPU machine (``gpu_suite.sh``), pack wheels for it, bring results back."""
