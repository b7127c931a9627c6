"""Exports beyond the re-importable JSON and the CSV of samples: Excel workbooks."""
