"""Importers from public skeleton datasets into skeleton-dataset/1."""
