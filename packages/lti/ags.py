"""LTI Assignment and Grade Services: a score for one launch's line item. The tool gets an
access token from the platform's token URL with a client-assertion JWT signed by its own key
(OAuth 2 client credentials, private_key_jwt), then posts the score."""

from __future__ import annotations

import json
import secrets
import time
import urllib.error
import urllib.parse
import urllib.request
from datetime import datetime, timezone

SCORE_SCOPE = "https://purl.imsglobal.org/spec/lti-ags/scope/score"
TIMEOUT_S = 15


class GradeError(Exception):
    pass


def _post(url: str, body: bytes, headers: dict) -> dict | None:
    request = urllib.request.Request(url, data=body, headers=headers, method="POST")
    try:
        with urllib.request.urlopen(request, timeout=TIMEOUT_S) as resp:
            payload = resp.read()
    except urllib.error.HTTPError as exc:
        detail = exc.read(500).decode("utf-8", "replace")
        raise GradeError(f"{url} answered {exc.code}: {detail}") from exc
    except (urllib.error.URLError, OSError) as exc:
        raise GradeError(f"{url} could not be reached: {exc}") from exc
    return json.loads(payload) if payload.strip() else None


def access_token(platform: dict, sign, scopes: list[str]) -> str:
    t = int(time.time())
    assertion = sign({"iss": platform["client_id"], "sub": platform["client_id"], "aud": platform["auth_token_url"],
                      "iat": t, "exp": t + 300, "jti": secrets.token_urlsafe(16)})
    form = urllib.parse.urlencode({
        "grant_type": "client_credentials",
        "client_assertion_type": "urn:ietf:params:oauth:client-assertion-type:jwt-bearer",
        "client_assertion": assertion, "scope": " ".join(scopes),
    }).encode()
    answer = _post(platform["auth_token_url"], form, {"Content-Type": "application/x-www-form-urlencoded",
                                                      "Accept": "application/json"})
    token = (answer or {}).get("access_token")
    if not isinstance(token, str) or not token:
        raise GradeError("the platform's token URL gave no access token")
    return token


def scores_url(lineitem: str) -> str:
    """``<lineitem>/scores``, keeping the line item URL's query (some platforms put ids there)."""
    parts = urllib.parse.urlsplit(lineitem)
    return urllib.parse.urlunsplit(parts._replace(path=parts.path.rstrip("/") + "/scores"))


def post_score(platform: dict, sign, ags: dict, user_sub: str, score: float, maximum: float, comment: str = "") -> None:
    lineitem = ags.get("lineitem")
    if not lineitem:
        raise GradeError("the course did not give this launch a grade line item (AGS)")
    if SCORE_SCOPE not in ags.get("scope", []):
        raise GradeError("the course did not allow this tool to post scores (AGS score scope)")
    token = access_token(platform, sign, [SCORE_SCOPE])
    body = {"userId": user_sub, "scoreGiven": score, "scoreMaximum": maximum, "comment": comment[:1000],
            "activityProgress": "Completed", "gradingProgress": "FullyGraded",
            "timestamp": datetime.now(timezone.utc).isoformat(timespec="milliseconds")}
    _post(scores_url(lineitem), json.dumps(body).encode(),
          {"Content-Type": "application/vnd.ims.lis.v1.score+json", "Authorization": f"Bearer {token}"})
