"""Pydantic request and response schemas (XCreate, XUpdate, XRead, XPage), apart from ORM models."""
