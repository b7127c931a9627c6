"""Accounts: who is asking (users, sessions, tokens, scopes) and the audit trail of their acts."""
