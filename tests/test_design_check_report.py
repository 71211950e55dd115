"""The summary and the report of a design's simulation check (no sampling)."""

from __future__ import annotations

import base64
import json
import re

import numpy as np
import pytest

from bayesgran.design.check import contraction_summary
from bayesgran.report._html import num
from bayesgran.report.design import build_check_report

# (sd before, top predicted, top realised, bottom predicted, bottom realised) per truth;
# in the third the bottom-ranked candidate contracts more.
TRUTHS = [(0.30, 1.2, 1.4, 0.10, 0.30),
          (0.15, 1.1, 0.9, 0.00, 0.05),
          (0.20, 0.4, 0.1, 0.05, 0.25),
          (0.40, 1.3, 1.2, 0.15, -0.10)]


def _rows(truths=TRUTHS):
    return [{"sd_before": sd, "ranking": ["wide & big", "narrow"],
             "top": {"candidate": "wide & big", "predicted_eig": tp,
                     "predicted_eig_se": 0.01, "realised": tr},
             "bottom": {"candidate": "narrow", "predicted_eig": bp, "realised": br}}
            for sd, tp, tr, bp, br in truths]


def _check_json(tmp_path, truths=TRUTHS):
    path = tmp_path / "check.json"
    path.write_text(json.dumps({"seconds": 12.5, "target": "ln sigma_n(10 mm)",
                                "summary": None, "truths": _rows(truths)}))
    return path


def _mean_se(x):
    x = np.asarray(x, dtype=float)
    return x.mean(), np.sqrt(((x - x.mean()) ** 2).sum() / (x.size - 1) / x.size)


def test_contraction_summary_matches_hand_computed_means_and_se():
    t = np.array(TRUTHS)
    summary = contraction_summary(_rows())
    for label, (pred, real) in {"top": (t[:, 1], t[:, 2]),
                                "bottom": (t[:, 3], t[:, 4])}.items():
        s = summary[label]
        assert s["predicted_mean"] == pytest.approx(pred.mean())
        assert (s["realised_mean"], s["realised_se"]) == pytest.approx(_mean_se(real))
        assert (s["difference_mean"], s["difference_se"]) == pytest.approx(
            _mean_se(real - pred))
    lead = summary["top_minus_bottom_realised"]
    assert (lead["mean"], lead["se"]) == pytest.approx(_mean_se(t[:, 2] - t[:, 4]))
    assert lead["truths_where_top_contracts_more"] == 3 and lead["truths"] == 4


def test_contraction_summary_sets_the_importance_sampling_reference_beside_both():
    """With ``reference_is_eig`` in every row: realised and predicted minus it, by hand;
    without it in one row: no such entry."""
    rows, t = _rows(), np.array(TRUTHS)
    ref = np.array([1.0, 0.8, 0.3, 1.1])
    for r, v in zip(rows, ref):
        r["top"]["reference_is_eig"] = v
    top = contraction_summary(rows)["top"]
    assert top["reference_is_mean"] == pytest.approx(ref.mean())
    assert (top["realised_minus_reference_is_mean"],
            top["realised_minus_reference_is_se"]) == pytest.approx(_mean_se(t[:, 2] - ref))
    assert (top["predicted_minus_reference_is_mean"],
            top["predicted_minus_reference_is_se"]) == pytest.approx(_mean_se(t[:, 1] - ref))
    del rows[0]["top"]["reference_is_eig"]
    assert "reference_is_mean" not in contraction_summary(rows)["top"]
    assert "reference_is_mean" not in contraction_summary(rows)["bottom"]


def test_a_truth_where_the_bottom_contracts_more_is_not_counted(tmp_path):
    lead = contraction_summary(_rows(TRUTHS[2:3] * 2))["top_minus_bottom_realised"]
    assert lead["truths_where_top_contracts_more"] == 0 and lead["mean"] < 0
    html = build_check_report(_check_json(tmp_path)).read_text(encoding="utf-8")
    assert html.count('class="flag"') == 1
    assert re.search(r'<td class="name">3</td><td>0\.2</td>.*?<td>0\.4</td>'
                     r'<td class="flag" title="[^"]+">0\.1</td>', html)


def test_one_truth_has_no_se_and_no_truths_are_refused(tmp_path):
    summary = contraction_summary(_rows(TRUTHS[:1]))
    assert np.isnan(summary["top"]["realised_se"])
    assert summary["top_minus_bottom_realised"]["mean"] == pytest.approx(1.1)
    html = build_check_report(_check_json(tmp_path, TRUTHS[:1])).read_text(encoding="utf-8")
    assert "1 of the 10 truths the issue asks for" in html and "an se needs two" in html
    with pytest.raises(ValueError, match="at least one truth"):
        contraction_summary([])


def test_check_report_has_the_figure_the_truths_and_the_summary(tmp_path):
    path = build_check_report(_check_json(tmp_path), tmp_path / "out", title="Check <x>")
    assert path == tmp_path / "out" / "report.html"
    html = path.read_text(encoding="utf-8")
    png = re.search(r'<img src="data:image/png;base64,([^"]+)" alt="check">', html)
    assert base64.b64decode(png.group(1)) == (tmp_path / "out/figures/check.png").read_bytes()
    assert "<title>Check &lt;x&gt;</title>" in html and "ln sigma_n(10 mm)" in html
    assert "12.5 s" in html and "wide &amp; big" in html
    assert html.count('<td class="name">wide &amp; big</td>') == 4
    assert '<td class="name">4</td><td>0.4</td>' in html
    summary = contraction_summary(_rows())
    for label in ("top", "bottom"):
        s = summary[label]
        assert (f"<td>{num(s['predicted_mean'])}</td>"
                f"<td>{num(s['realised_mean'])} &plusmn; {num(s['realised_se'])}</td>"
                f"<td>{num(s['difference_mean'])} &plusmn; {num(s['difference_se'])}</td>"
                in html)
    lead = summary["top_minus_bottom_realised"]
    assert f"{num(lead['mean'])} &plusmn; {num(lead['se'])} nats" in html
    assert "contracts more in 3 of 4 truths" in html
    assert "4 of the 10 truths the issue asks for" in html


def test_ten_truths_need_no_note_and_the_report_sits_beside_the_json(tmp_path):
    path = build_check_report(_check_json(tmp_path, (TRUTHS * 3)[:10]))
    assert path == tmp_path / "report.html"
    html = path.read_text(encoding="utf-8")
    assert "of the 10 truths" not in html and "contracts more in 8 of 10 truths" in html
