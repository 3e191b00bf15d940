"""Every menu page on a small phone (360x740, touch), as an admin with the simulated robot: no
page scrolls sideways, and every button and link is at least 40x40 px (a finger, not a cursor)."""

import pytest
from playwright.sync_api import expect
from ui import ui_login

pytestmark = pytest.mark.e2e
SMALL_PHONE = {"viewport": {"width": 360, "height": 740}, "is_mobile": True, "has_touch": True}
MIN_TAP = 40
# links inside running text, where a 40 px box would break the sentence (selector, why)
INLINE_TEXT_LINKS = [
    "main p a",  # a link in a sentence of a paragraph
    "main li > p a",
    ".footer a",
]

MEASURE = """(inline) => {
  const visible = (el) => { const r = el.getBoundingClientRect(); const s = getComputedStyle(el);
    return r.width > 0 && r.height > 0 && s.visibility !== "hidden"; };
  const small = [];
  for (const el of document.querySelectorAll("a[href], button, summary, [role=button], input[type=submit]")) {
    if (!visible(el) || el.closest("details:not([open]) > :not(summary)") || inline.some((sel) => el.matches(sel))) continue;
    const r = el.getBoundingClientRect();
    if (r.width < %d || r.height < %d) {
      small.push(`${el.tagName.toLowerCase()}${el.id ? "#" + el.id : ""} "${(el.innerText || el.getAttribute("aria-label") || "").trim().slice(0, 30)}" ${Math.round(r.width)}x${Math.round(r.height)}`);
    }
  }
  const doc = document.documentElement;
  const clipped = (el) => { // inside a box that scrolls or clips sideways: it cannot widen the page
    for (let p = el.parentElement; p && p !== document.body; p = p.parentElement) {
      if (["auto", "scroll", "hidden", "clip"].includes(getComputedStyle(p).overflowX)) return true;
    }
    return false;
  };
  const reach = (el) => el.getBoundingClientRect().left + Math.max(el.scrollWidth, el.getBoundingClientRect().width);
  const wide = [...document.querySelectorAll("body *")].filter((el) => reach(el) > doc.clientWidth + 1 && !clipped(el)).slice(-4).map((el) => `${el.tagName.toLowerCase()}#${el.id}.${el.className} ${Math.round(reach(el))} ${(el.innerText || '').slice(0, 40)}`);
  return { scrollWidth: doc.scrollWidth, clientWidth: doc.clientWidth, small, wide };
}""" % (MIN_TAP, MIN_TAP)


def test_every_menu_page_fits_a_small_phone_and_has_finger_sized_targets(stack, new_page):
    w = new_page(**SMALL_PHONE)
    page = w.page
    ui_login(page, stack, "root")
    page.click(".nav-toggle")
    hrefs = page.locator("nav#nav a").evaluate_all("els => els.map((a) => a.getAttribute('href'))")
    assert len(hrefs) >= 10, hrefs
    problems = {}
    menu = page.evaluate(MEASURE, INLINE_TEXT_LINKS)  # the open menu itself
    if menu["small"]:
        problems["menu"] = menu["small"]
    for href in ["/", *hrefs]:
        page.goto(stack.url + href)
        expect(page.locator("#connection-status")).to_have_attribute("data-state", "online", timeout=10_000)
        page.wait_for_timeout(700)  # the page's scripts fill in tables, plots and buttons
        found = page.evaluate(MEASURE, INLINE_TEXT_LINKS)
        issues = []
        if found["scrollWidth"] > found["clientWidth"]:
            issues.append(f"scrolls sideways: {found['scrollWidth']} px in {found['clientWidth']}: {found['wide']}")
        issues += found["small"]
        if issues:
            problems[href] = issues
    assert problems == {}, "\n".join(f"{k}: {v}" for k, v in problems.items())
    assert w.errors == []
