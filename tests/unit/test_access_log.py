"""The development server's access log filter: colour codes removed, polls counted, not logged each time."""

import logging

from dashboard.web.access_log import AccessLogFilter


class Clock:
    t = 0.0

    def __call__(self):
        return self.t


def access(line, status="200"):
    return logging.LogRecord("werkzeug", logging.INFO, __file__, 1, '"%s" %s %s', (line, status, "-"), None)


def test_colour_codes_are_removed_from_messages_and_arguments():
    f = AccessLogFilter()
    banner = logging.LogRecord("werkzeug", logging.INFO, __file__, 1,
                               "\x1b[31m\x1b[1mWARNING: This is a development server.\x1b[0m", (), None)
    assert f.filter(banner) and banner.getMessage() == "WARNING: This is a development server."
    refused = access("\x1b[31m\x1b[1mGET /api/teleop/duckiebot/state HTTP/1.1\x1b[0m", "401")
    assert f.filter(refused) and refused.getMessage() == '"GET /api/teleop/duckiebot/state HTTP/1.1" 401 -'


def test_a_polled_api_read_is_logged_once_a_minute_with_a_count():
    clock = Clock()
    f = AccessLogFilter(window_s=60, clock=clock)
    kept = []
    for i in range(301):  # the Drive page's 200 ms poll, for a minute
        record = access(f"GET /api/teleop/duckiebot/state?n={i} HTTP/1.1")
        if f.filter(record):
            kept.append(record.getMessage())
        clock.t += 0.2
    assert kept == ['"GET /api/teleop/duckiebot/state?n=0 HTTP/1.1" 200 -',
                    '"GET /api/teleop/duckiebot/state?n=300 HTTP/1.1" 200 - (and 299 more like it in 60 s)']


def test_pages_writes_and_errors_are_always_logged():
    f = AccessLogFilter(clock=Clock())
    for line, status in [("GET /core/users HTTP/1.1", "200"), ("POST /api/core/users HTTP/1.1", "201"),
                         ("GET /api/core/users HTTP/1.1", "403")]:
        assert f.filter(access(line, status)) and f.filter(access(line, status)), line
