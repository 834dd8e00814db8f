"""Short reprs (#24): a result, its trajectory, a problem and a lap print in a line, not in
tens of thousands of characters; a result is a table in Jupyter."""

from damper_casadi.fit.problem_file import load_problem


def test_results_problems_laps_and_trajectories_print_in_a_line():
    prob = load_problem("half4_linear", quick=True)
    res = prob.solve()
    for obj, head in ((res, "FitResult("), (res.trajectory, "Trajectory("), (prob, "FitProblem("),
                      (prob.lap, "Lap(")):
        text = repr(obj)
        assert text.startswith(head) and len(text) < 600 and "\n" not in text, text
    assert "Solve_Succeeded" in repr(res) and "c=" in repr(res)
    html = res._repr_html_()
    assert "<table>" in html and "optimum" in html and "half4_linear" in html


def test_modes_and_root_loci_print_in_a_line_and_are_tables_in_jupyter():
    from damper_casadi.analysis.rootlocus import root_locus
    from damper_casadi.catalog import Model

    m = Model.load("quarter_car_2dof")
    modes = m.modes()
    text = repr(modes)
    assert text.startswith("ModalResult(2 modes:") and "\n" not in text and len(text) < 300
    html = modes._repr_html_()
    assert html.count("<tr>") == 3 and "f [Hz]" in html and f"{modes.modes[0].freq_hz:.4f}" in html
    rl = root_locus(m)
    assert repr(rl).startswith("RootLocus(quarter_car_2dof:") and "\n" not in repr(rl)
    html = rl._repr_html_()
    final = rl.table(-1)
    assert html.count("<tr>") == len(final) + 1 and f"{final[0].zeta:.4f}" in html
