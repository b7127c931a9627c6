"""xAPI: statements of training events written to a durable outbox with their events and sent
to a learning record store by a background sender (docs/xapi.md)."""
