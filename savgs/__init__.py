"""The ``savgs`` CLI and orchestration: MIL/SIL/HIL runners, replay, metrics, reports."""
