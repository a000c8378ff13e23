"""Paper §5: experiment grids, executor, section outputs, tables, figures, bands and report."""
