"""What a reviewer reads: Rerun recordings, figures and reports."""
