"""A request's transaction commits before its response is sent: a 2xx means it is stored."""

from __future__ import annotations

from sqlalchemy.orm import Session


def test_commit_happens_before_the_response_starts(app, as_instructor, session_factory):
    events: list[str] = []

    class RecordingSession(Session):
        def commit(self) -> None:
            super().commit()
            events.append("commit")

    session_factory.class_ = RecordingSession
    inner = app.middleware_stack or app.build_middleware_stack()

    async def recording_app(scope, receive, send):  # type: ignore[no-untyped-def]
        async def recording_send(message):  # type: ignore[no-untyped-def]
            if message["type"] == "http.response.start":
                events.append("response")
            await send(message)

        await inner(scope, receive, recording_send)

    app.middleware_stack = recording_app
    response = as_instructor.post("/api/v1/instruments", json={"serial": "TX-1", "name": "Tx"})
    assert response.status_code == 201
    assert events[-2:] == ["commit", "response"]
