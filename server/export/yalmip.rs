//! The YALMIP export: a stand-alone MATLAB/Octave script that rebuilds and solves every LMI
//! of a design with YALMIP (see the [module doc](super) for what it poses and decides).
//!
//! The data of each criterion is written as MATLAB literals (cell arrays of terms, matrices
//! with the shortest round-trip digits of every entry), followed by one generic loop,
//! [`PROGRAM`]. The script defines no functions, so it runs unchanged as a MATLAB script and as
//! an Octave script. The solver is YALMIP's default SDP solver (SeDuMi, SDPT3, MOSEK, … —
//! whichever is installed); set `SOLVER` at the top to choose one.

use nalgebra::DMatrix;

use super::{DesignLmis, ExportedLmi, block_terms, mat_kind, num, scalar_kind, studio_line};
use crate::lmi::model::Term;

/// A matrix literal `[a b; c d]`.
fn lit(m: &DMatrix<f64>) -> String {
    let rows: Vec<String> =
        (0..m.nrows()).map(|i| (0..m.ncols()).map(|j| num(m[(i, j)])).collect::<Vec<_>>().join(" ")).collect();
    format!("[{}]", rows.join("; "))
}

/// A row vector literal.
fn row<T: std::fmt::Display>(v: impl IntoIterator<Item = T>) -> String {
    format!("[{}]", v.into_iter().map(|x| x.to_string()).collect::<Vec<_>>().join(" "))
}

/// A MATLAB string literal on one line: quotes doubled, control characters (a newline would
/// end the comment or the literal it stands in) written as spaces.
fn s(text: &str) -> String {
    let one_line: String = text.chars().map(|c| if c.is_control() { ' ' } else { c }).collect();
    format!("'{}'", one_line.replace('\'', "''"))
}

/// The data of one criterion as MATLAB statements filling `problems{q}` (1-based indices).
fn problem_code(q: usize, l: &ExportedLmi<'_>) -> String {
    let p = l.problem;
    let sc = &l.scaling;
    let mut out = String::new();
    let pre = format!("problems{{{q}}}");
    out.push_str(&format!("% {}\n", studio_line(l)));
    out.push_str(&format!("{pre}.key = {};\n", s(&l.key)));
    out.push_str(&format!("{pre}.path = {};\n", s(&l.path)));
    let (feasible, margin) = (
        match l.result.feasible {
            Some(true) => "1",
            Some(false) => "0",
            None => "NaN",
        },
        if l.result.margin.is_finite() { num(l.result.margin) } else { "NaN".into() },
    );
    out.push_str(&format!("{pre}.studio_feasible = {feasible};  % 1, 0, or NaN for undecided\n"));
    out.push_str(&format!("{pre}.studio_margin = {margin};\n"));
    out.push_str(&format!("{pre}.mat_vars = cell(1, {});\n", p.mat_vars.len()));
    for (v, (info, c)) in p.mat_vars.iter().zip(&sc.mat).enumerate() {
        out.push_str(&format!(
            "{pre}.mat_vars{{{}}} = {{{}, {}, {}, {}, {}}};  % name, kind, rows, cols, scale c\n",
            v + 1,
            s(&info.name),
            s(mat_kind(info.kind)),
            info.rows,
            info.cols,
            num(*c)
        ));
    }
    out.push_str(&format!("{pre}.scalar_vars = cell(1, {});\n", p.scalar_vars.len()));
    for (v, (info, c)) in p.scalar_vars.iter().zip(&sc.scalar).enumerate() {
        out.push_str(&format!(
            "{pre}.scalar_vars{{{}}} = {{{}, {}, {}}};  % name, kind, scale c\n",
            v + 1,
            s(&info.name),
            s(scalar_kind(info.kind)),
            num(*c)
        ));
    }
    out.push_str(&format!("{pre}.lmis = cell(1, {});\n", p.lmis.len()));
    for (k, (lmi, d)) in p.lmis.iter().zip(&sc.blocks).enumerate() {
        let lp = format!("{pre}.lmis{{{}}}", k + 1);
        out.push_str(&format!("{lp}.name = {};\n", s(&lmi.name)));
        out.push_str(&format!("{lp}.sizes = {};\n", row(lmi.sizes.iter())));
        out.push_str(&format!("{lp}.d = {};\n", row(d.iter().map(|x| num(*x)))));
        let terms = block_terms(lmi);
        out.push_str(&format!(
            "{lp}.terms = cell(1, {});  % {{kind, i, j, var, L or C, R, transposed}}\n",
            terms.len()
        ));
        for (n, (i, j, t)) in terms.into_iter().enumerate() {
            let body = match t {
                Term::Var { var, left, right, transposed } => format!(
                    "'var', {}, {}, {}, {}, {}, {}",
                    i + 1,
                    j + 1,
                    var.index() + 1,
                    lit(left),
                    lit(right),
                    if *transposed { "true" } else { "false" }
                ),
                Term::Scalar { var, coeff } => {
                    format!("'scalar', {}, {}, {}, {}, [], false", i + 1, j + 1, var.index() + 1, lit(coeff))
                }
                Term::Const(c) => format!("'const', {}, {}, 0, {}, [], false", i + 1, j + 1, lit(c)),
            };
            out.push_str(&format!("{lp}.terms{{{}}} = {{{body}}};\n", n + 1));
        }
    }
    out
}

/// The whole script.
pub fn script(d: &DesignLmis<'_>, request_json: &str) -> String {
    let st = d.settings;
    let mut o = String::new();
    o.push_str(&format!(
        "% Every LMI of the ftsmc-studio design {}, rebuilt in YALMIP.\n",
        s(d.name.unwrap_or("(unnamed)"))
    ));
    o.push_str(&format!(
        "% Generated by ftsmc-studio {}. Stand-alone: needs YALMIP (yalmip.github.io) and an SDP solver.\n",
        env!("CARGO_PKG_VERSION")
    ));
    o.push_str(HEADER);
    o.push_str(&super::provenance(d, request_json, "%"));
    o.push_str("\nSOLVER = '';  % '' = YALMIP's choice; e.g. 'mosek', 'sedumi', 'sdpt3'\n");
    o.push_str("% The studio's LMI settings (SPEC §7 normalisation and tolerances).\n");
    o.push_str(&format!("margin_tol = {};\n", num(st.margin_tol)));
    o.push_str(&format!("scalar_bound = {};\n", num(st.scalar_bound)));
    o.push_str(&format!("free_bound = {};\n\n", num(st.free_bound)));
    o.push_str(&format!("problems = cell(1, {});\n", d.lmis.len()));
    for (q, l) in d.lmis.iter().enumerate() {
        o.push('\n');
        o.push_str(&problem_code(q + 1, l));
    }
    o.push_str(PROGRAM);
    o
}

const HEADER: &str = r#"%
% Each criterion is the studio's problem M_k(X) < 0 (k = 1..K), X > 0, x > 0 for the positive
% variables, posed as the margin program of SPEC §7 on the studio's own equilibration
% (X_v = c_v Xh_v, LMI k congruent-scaled by D_k = blockdiag(d_k,i I)):
%
%   maximise t  s.t.  D_k M_k(c Xh) D_k <= -t I,   t I <= Xh <= I for X > 0,
%                     t <= xh <= scalar_bound for x > 0,   |free entries| <= free_bound,   t <= 1.
%
% Verdict (as the studio's): feasible when the solver reports success, t* > margin_tol times
% the geometric mean size of the scaled terms, and the independent check passes: the
% eigenvalues of the ORIGINAL blocks M_k(X) at X = c Xh, of -X and of -x, each below minus its
% rounding level 8 eps N sum|term|_F; infeasible when solved with t* <= tol (unless the point
% passes the check by more than tol on the scaled problem); otherwise undecided (null).
%
% Output: a table comparing each criterion with the studio, then, as the LAST line, one JSON
% object {name: {"feasible": true | false | null, "margin": t* | null}}.
"#;

/// The solver loop of every YALMIP export (no functions: a script for MATLAB and Octave).
pub const PROGRAM: &str = r#"
% ---------------------------------------------------------------------------------------
% The margin program and the verdict, criterion by criterion.
json = '{';
for q = 1:numel(problems)
  P = problems{q};
  nv = numel(P.mat_vars); ns = numel(P.scalar_vars);
  Xh = cell(1, nv); sh = cell(1, ns);
  for v = 1:nv
    mv = P.mat_vars{v};
    if mv{3} == 0 || mv{4} == 0
      Xh{v} = zeros(mv{3}, mv{4});
    elseif strcmp(mv{2}, 'full')
      Xh{v} = sdpvar(mv{3}, mv{4}, 'full');
    else
      Xh{v} = sdpvar(mv{3}, mv{3}, 'symmetric');
    end
  end
  for v = 1:ns
    sh{v} = sdpvar(1, 1);
  end
  t = sdpvar(1, 1);
  F = [t <= 1];
  Morig = cell(1, numel(P.lmis));   % the ORIGINAL blocks at X = c Xh, for the check
  Tnorm = cell(1, numel(P.lmis));   % their terms, for the rounding level
  Mscal = cell(1, numel(P.lmis));   % the scaled blocks, for the scaled check
  logs = [];
  for k = 1:numel(P.lmis)
    L = P.lmis{k};
    nb = numel(L.sizes);
    B = cell(nb, nb); Bo = cell(nb, nb); Tnorm{k} = {};
    for a = 1:nb
      for b = 1:nb
        B{a, b} = zeros(L.sizes(a), L.sizes(b)); Bo{a, b} = zeros(L.sizes(a), L.sizes(b));
      end
    end
    for n = 1:numel(L.terms)
      T = L.terms{n};
      i = T{2}; j = T{3};
      f = L.d(i) * L.d(j);
      if strcmp(T{1}, 'var')
        c = P.mat_vars{T{4}}{5};
        X = Xh{T{4}};
        if T{7}, X = X'; end
        val = T{5} * X * T{6};
        sz = norm(T{5}, 'fro') * norm(T{6}, 'fro');
        f = f * c; fo = c;
      elseif strcmp(T{1}, 'scalar')
        c = P.scalar_vars{T{4}}{3};
        val = sh{T{4}} * T{5};
        sz = norm(T{5}, 'fro');
        f = f * c; fo = c;
      else
        val = T{5};
        sz = norm(T{5}, 'fro');
        fo = 1;
      end
      if f * sz > 0, logs(end + 1) = log(f * sz); end
      B{i, j} = B{i, j} + f * val;
      Bo{i, j} = Bo{i, j} + fo * val;
      Tnorm{k}{end + 1} = fo * val;
    end
    for a = 1:nb
      B{a, a} = (B{a, a} + B{a, a}') / 2; Bo{a, a} = (Bo{a, a} + Bo{a, a}') / 2;
      for b = a + 1:nb
        B{a, b} = B{b, a}'; Bo{a, b} = Bo{b, a}';
      end
    end
    N = sum(L.sizes);
    if N > 0
      live = find(L.sizes > 0);
      M = []; Mo = [];
      for a = live
        Mr = []; Mor = [];
        for b = live
          Mr = [Mr, B{a, b}]; Mor = [Mor, Bo{a, b}];
        end
        M = [M; Mr]; Mo = [Mo; Mor];
      end
      F = [F, M + t * eye(N) <= 0];
      Mscal{k} = M; Morig{k} = Mo;
    end
  end
  for v = 1:nv
    mv = P.mat_vars{v};
    if mv{3} == 0 || mv{4} == 0, continue; end
    if strcmp(mv{2}, 'sym_pd')
      F = [F, Xh{v} - t * eye(mv{3}) >= 0, eye(mv{3}) - Xh{v} >= 0];
    else
      F = [F, -free_bound <= Xh{v}(:) <= free_bound];
    end
  end
  for v = 1:ns
    if strcmp(P.scalar_vars{v}{2}, 'pos')
      F = [F, sh{v} >= t, sh{v} <= scalar_bound];
    else
      F = [F, -free_bound <= sh{v} <= free_bound];
    end
  end
  if isempty(SOLVER)
    ops = sdpsettings('verbose', 0);
  else
    ops = sdpsettings('verbose', 0, 'solver', SOLVER);
  end
  diagnostics = optimize(F, -t, ops);
  margin = value(t);
  if isempty(logs), typical = 1; else, typical = exp(mean(logs)); end
  tol = margin_tol * typical;
  % The independent check, on the original blocks at X = c Xh.
  passes = true; scaled_max = -Inf;
  for k = 1:numel(P.lmis)
    if isempty(Morig{k}), continue; end
    m = value(Morig{k}); m = (m + m') / 2;
    ms = value(Mscal{k});
    if ~all(isfinite(m(:))) || ~all(isfinite(ms(:)))   % no point returned (e.g. no solver)
      passes = false; scaled_max = NaN; continue;
    end
    s = 0;
    for n = 1:numel(Tnorm{k}), s = s + norm(value(Tnorm{k}{n}), 'fro'); end
    passes = passes && max(eig(m)) < -8 * eps * size(m, 1) * s;
    scaled_max = max(scaled_max, max(eig((ms + ms') / 2)));
  end
  for v = 1:nv
    mv = P.mat_vars{v};
    if strcmp(mv{2}, 'sym_pd') && mv{3} > 0
      x = mv{5} * value(Xh{v}); xs = value(Xh{v});
      if ~all(isfinite(x(:))), passes = false; scaled_max = NaN; continue; end
      passes = passes && -min(eig((x + x') / 2)) < -8 * eps * mv{3} * norm(x, 'fro');
      scaled_max = max(scaled_max, -min(eig((xs + xs') / 2)));
    end
  end
  for v = 1:ns
    if strcmp(P.scalar_vars{v}{2}, 'pos')
      x = P.scalar_vars{v}{3} * value(sh{v});
      passes = passes && -x < -8 * eps * abs(x);
      scaled_max = max(scaled_max, -value(sh{v}));
    end
  end
  passes = passes && all(isfinite(margin));
  certifies = passes && isfinite(scaled_max) && scaled_max < -tol;
  solved = diagnostics.problem == 0;
  if solved && margin > tol
    if passes, feasible = 'true'; else, feasible = 'null'; end
  elseif solved
    if certifies, feasible = 'null'; else, feasible = 'false'; end
  elseif certifies
    feasible = 'true';
  else
    feasible = 'null';
  end
  if isfinite(margin), mtext = sprintf('%.17g', margin); else, mtext = 'null'; end
  fprintf('%-58s %-10s %14s   studio %d / %.6e   (%s)\n', P.key, feasible, mtext, P.studio_feasible, P.studio_margin, diagnostics.info);
  if q > 1, json = [json, ', ']; end
  json = [json, sprintf('"%s": {"feasible": %s, "margin": %s}', P.key, feasible, mtext)];
end
json = [json, '}'];
disp(json);
"#;
