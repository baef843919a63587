"""Stage 8: figures (``*_data`` apart from ``*_plot``), tables and the rendered reports."""
