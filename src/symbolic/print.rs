//! Printing: plain `.ocp` text (minimal parentheses, readable back) and LaTeX.

use super::{Arena, ExprId, Func, Node, small_ratio};

const SUM: u8 = 1;
const PROD: u8 = 2;
const NEG: u8 = 3;
const POW: u8 = 4;
const ATOM: u8 = 5;

/// Formats a number so that it reads back to the same `f64`.
pub fn fmt_num(v: f64) -> String {
    if v == v.round() && v.abs() < 1e15 {
        return format!("{}", v as i64);
    }
    let plain = format!("{v}");
    let sci = format!("{v:e}");
    if plain.len() > 6 && sci.len() < plain.len() { sci } else { plain }
}

/// A product split for printing: sign, numerator and denominator factors.
struct Fraction {
    negative: bool,
    num_coeff: f64,
    den_coeff: f64,
    numer: Vec<ExprId>,
    /// Denominator factors as (base, positive exponent).
    denom: Vec<(ExprId, f64)>,
}

fn fraction(a: &Arena, coeff: f64, factors: &[ExprId]) -> Fraction {
    let negative = coeff < 0.0;
    let (num_coeff, den_coeff) = small_ratio(coeff.abs()).unwrap_or((coeff.abs(), 1.0));
    let mut numer = Vec::new();
    let mut denom = Vec::new();
    for &f in factors {
        match a.node(f) {
            Node::Pow(b, x) if a.as_num(*x).is_some_and(|v| v < 0.0) => {
                denom.push((*b, -a.as_num(*x).unwrap_or(1.0)));
            }
            _ => numer.push(f),
        }
    }
    Fraction { negative, num_coeff, den_coeff, numer, denom }
}

/// The leading coefficient and remaining factors of an expression seen as a product.
fn as_product(a: &Arena, e: ExprId) -> (f64, Vec<ExprId>) {
    match a.node(e) {
        Node::Mul(fs) => match a.as_num(fs[0]) {
            Some(c) => (c, fs[1..].to_vec()),
            None => (1.0, fs.to_vec()),
        },
        Node::Num(b) => (f64::from_bits(*b), Vec::new()),
        _ => (1.0, vec![e]),
    }
}

fn is_negative_term(a: &Arena, e: ExprId) -> bool {
    as_product(a, e).0 < 0.0
}

/// The terms of a sum with the first positive one moved to the front (`1 - x`, not `-x + 1`).
fn positive_first(a: &Arena, ts: &[ExprId]) -> Vec<ExprId> {
    let mut v = ts.to_vec();
    if let Some(i) = v.iter().position(|&t| !is_negative_term(a, t)) {
        let t = v.remove(i);
        v.insert(0, t);
    }
    v
}

/// What differs between the printers; the walk over the expression (precedences, signs of
/// sums, products and powers) is shared by [`show`].
trait Style {
    fn arena(&self) -> &Arena;
    fn number(&self, v: f64) -> String;
    fn symbol(&self, name: &str) -> String;
    fn paren(&self, s: &str) -> String;
    /// `b^x`, `v` the exponent when it is a non-negative number.
    fn power(&self, b: ExprId, x: ExprId, v: Option<f64>) -> String;
    fn product(&self, coeff: f64, factors: &[ExprId]) -> (String, u8);
    fn call(&self, f: Func, args: &[ExprId]) -> String;

    fn show(&self, e: ExprId) -> (String, u8)
    where
        Self: Sized,
    {
        show(self, e)
    }

    fn wrap(&self, e: ExprId, min: u8) -> String
    where
        Self: Sized,
    {
        wrap(self, e, min)
    }
}

/// An expression printed, with the precedence of its outermost operator.
fn show(st: &impl Style, e: ExprId) -> (String, u8) {
    let a = st.arena();
    match a.node(e) {
        Node::Num(b) => {
            let v = f64::from_bits(*b);
            (st.number(v), if v < 0.0 { NEG } else { ATOM })
        }
        Node::Sym(s) => (st.symbol(a.sym_name(*s)), ATOM),
        Node::Add(ts) => {
            let ts = positive_first(a, ts);
            let mut out = show(st, ts[0]).0;
            for &t in &ts[1..] {
                if is_negative_term(a, t) {
                    let (c, fs) = as_product(a, t);
                    out.push_str(" - ");
                    out.push_str(&st.product(-c, &fs).0);
                } else {
                    out.push_str(" + ");
                    out.push_str(&show(st, t).0);
                }
            }
            (out, SUM)
        }
        Node::Mul(_) => {
            let (c, fs) = as_product(a, e);
            st.product(c, &fs)
        }
        Node::Pow(b, x) => match a.as_num(*x) {
            Some(v) if v < 0.0 => st.product(1.0, &[e]),
            v => (st.power(*b, *x, v), POW),
        },
        Node::Call(f, args) => (st.call(*f, args), ATOM),
    }
}

/// `e` printed, in parentheses when it binds looser than `min`.
fn wrap(st: &impl Style, e: ExprId, min: u8) -> String {
    let (s, p) = show(st, e);
    if p < min { st.paren(&s) } else { s }
}

/// Plain-text printer. Output is valid `.ocp` expression syntax.
pub struct Text<'a> {
    a: &'a Arena,
}

impl<'a> Text<'a> {
    pub fn new(a: &'a Arena) -> Self {
        Text { a }
    }

    pub fn expr(&self, e: ExprId) -> String {
        show(self, e).0
    }

    fn numeric_power(&self, b: ExprId, v: f64) -> String {
        if v == 0.5 {
            format!("sqrt({})", self.expr(b))
        } else {
            format!("{}^{}", self.wrap(b, ATOM), fmt_num(v))
        }
    }
}

impl Style for Text<'_> {
    fn arena(&self) -> &Arena {
        self.a
    }

    fn number(&self, v: f64) -> String {
        fmt_num(v)
    }

    fn symbol(&self, name: &str) -> String {
        name.to_string()
    }

    fn paren(&self, s: &str) -> String {
        format!("({s})")
    }

    fn power(&self, b: ExprId, x: ExprId, v: Option<f64>) -> String {
        match v {
            Some(v) => self.numeric_power(b, v),
            None => format!("{}^{}", self.wrap(b, ATOM), self.wrap(x, ATOM)),
        }
    }

    fn call(&self, f: Func, args: &[ExprId]) -> String {
        let args: Vec<String> = args.iter().map(|&x| self.expr(x)).collect();
        format!("{}({})", f.name(), args.join(", "))
    }
    fn product(&self, coeff: f64, factors: &[ExprId]) -> (String, u8) {
        let fr = fraction(self.a, coeff, factors);
        let mut numer: Vec<(String, u8)> = Vec::new();
        if fr.num_coeff != 1.0 || (fr.numer.is_empty() && fr.denom.is_empty()) {
            numer.push((fmt_num(fr.num_coeff), ATOM));
        }
        for &f in &fr.numer {
            let (s, p) = self.show(f);
            numer.push(if p < PROD { (format!("({s})"), ATOM) } else { (s, p) });
        }
        let mut denom: Vec<(String, u8)> = Vec::new();
        if fr.den_coeff != 1.0 {
            denom.push((fmt_num(fr.den_coeff), ATOM));
        }
        for &(b, v) in &fr.denom {
            denom.push(if v == 1.0 {
                let (s, p) = self.show(b);
                if p < PROD { (format!("({s})"), ATOM) } else { (s, p) }
            } else {
                (self.numeric_power(b, v), POW)
            });
        }
        let (mut s, mut prec) = match numer.len() {
            0 => ("1".to_string(), ATOM),
            1 => numer[0].clone(),
            _ => (numer.iter().map(|x| x.0.as_str()).collect::<Vec<_>>().join("*"), PROD),
        };
        if !denom.is_empty() {
            let d = if denom.len() == 1 && denom[0].1 >= POW {
                denom[0].0.clone()
            } else {
                format!("({})", denom.iter().map(|x| x.0.as_str()).collect::<Vec<_>>().join("*"))
            };
            s = format!("{s}/{d}");
            prec = PROD;
        }
        if fr.negative {
            s = format!("-{}", if prec < PROD { format!("({s})") } else { s });
            prec = NEG;
        }
        (s, prec)
    }
}

/// LaTeX printer (plain amsmath).
pub struct Latex<'a> {
    a: &'a Arena,
}

const GREEK: [&str; 24] = [
    "alpha", "beta", "gamma", "delta", "epsilon", "zeta", "eta", "theta", "iota", "kappa", "lambda", "mu",
    "nu", "xi", "pi", "rho", "sigma", "tau", "upsilon", "phi", "chi", "psi", "omega", "varphi",
];
const GREEK_UPPER: [&str; 11] =
    ["Gamma", "Delta", "Theta", "Lambda", "Xi", "Pi", "Sigma", "Upsilon", "Phi", "Psi", "Omega"];
const GREEK_CHARS: &str = "αβγδεζηθικλμνξπρστυφχψω";
const GREEK_CHAR_NAMES: [&str; 23] = [
    "alpha", "beta", "gamma", "delta", "epsilon", "zeta", "eta", "theta", "iota", "kappa", "lambda", "mu",
    "nu", "xi", "pi", "rho", "sigma", "tau", "upsilon", "phi", "chi", "psi", "omega",
];

/// A symbol name in LaTeX: Greek letters as commands, `x1` as `x_{1}`, `p_x` as `p_{x}`,
/// `thetadot` as `\dot{\theta}`, `x(tf)` as `x(t_{f})`.
pub fn latex_name(name: &str) -> String {
    if let Some(open) = name.find('(') {
        let inner = name[open + 1..].trim_end_matches(')');
        return format!("{}({})", latex_name(&name[..open]), latex_name(inner));
    }
    if let Some((head, tail)) = name.split_once('_')
        && !head.is_empty()
        && !tail.is_empty()
    {
        return format!("{}_{{{}}}", latex_name(head), latex_name(tail));
    }
    for (suffix, cmd) in [("ddot", "\\ddot"), ("dot", "\\dot")] {
        if let Some(stem) = name.strip_suffix(suffix)
            && !stem.is_empty()
        {
            return format!("{cmd}{{{}}}", latex_name(stem));
        }
    }
    if let Some(stem) = name.strip_suffix('\u{307}') {
        return format!("\\dot{{{}}}", latex_name(stem));
    }
    let digits = name.trim_start_matches(|c: char| !c.is_ascii_digit());
    let stem = &name[..name.len() - digits.len()];
    if !digits.is_empty() && !stem.is_empty() && digits.chars().all(|c| c.is_ascii_digit()) {
        return format!("{}_{{{}}}", latex_name(stem), digits);
    }
    if GREEK.contains(&name) || GREEK_UPPER.contains(&name) {
        return format!("\\{name}");
    }
    let mut chars = name.chars();
    if let (Some(c), None) = (chars.next(), chars.next()) {
        if let Some(i) = GREEK_CHARS.chars().position(|g| g == c) {
            return format!("\\{}", GREEK_CHAR_NAMES[i]);
        }
        if let Some(i) = "ΓΔΘΛΞΠΣΦΨΩ".chars().position(|g| g == c) {
            return format!(
                "\\{}",
                ["Gamma", "Delta", "Theta", "Lambda", "Xi", "Pi", "Sigma", "Phi", "Psi", "Omega"][i]
            );
        }
        if c == 'ℓ' {
            return "\\ell".into();
        }
        return c.to_string();
    }
    if name == "tf" {
        return "t_{f}".into();
    }
    format!("\\mathrm{{{name}}}")
}

impl<'a> Latex<'a> {
    pub fn new(a: &'a Arena) -> Self {
        Latex { a }
    }

    pub fn expr(&self, e: ExprId) -> String {
        show(self, e).0
    }

    fn paren(s: &str) -> String {
        format!("\\left({s}\\right)")
    }

    fn call_power(&self, f: Func, args: &[ExprId], power: Option<&str>) -> String {
        let args: Vec<String> = args.iter().map(|&x| self.expr(x)).collect();
        let joined = args.join(", ");
        let name = match f {
            Func::Sin => "\\sin",
            Func::Cos => "\\cos",
            Func::Tan => "\\tan",
            Func::Asin => "\\arcsin",
            Func::Acos => "\\arccos",
            Func::Atan => "\\arctan",
            Func::Sinh => "\\sinh",
            Func::Cosh => "\\cosh",
            Func::Tanh => "\\tanh",
            Func::Exp => "\\exp",
            Func::Log => "\\log",
            Func::Min => "\\min",
            Func::Max => "\\max",
            Func::Atan2 => "\\operatorname{atan2}",
            Func::Sign => "\\operatorname{sign}",
            Func::Sinc => "\\operatorname{sinc}",
            Func::Wrap => "\\operatorname{wrap}",
            Func::DSinc => "\\operatorname{sinc}'",
            Func::Abs => {
                let s = format!("\\left|{joined}\\right|");
                return match power {
                    Some(p) => format!("{s}^{{{p}}}"),
                    None => s,
                };
            }
        };
        match power {
            Some(p) => format!("{name}^{{{p}}}{}", Self::paren(&joined)),
            None => format!("{name}{}", Self::paren(&joined)),
        }
    }

    fn latex_power(&self, b: ExprId, exp: &str, v: f64) -> String {
        if v == 1.0 {
            return self.wrap(b, PROD + 1);
        }
        if v == 0.5 {
            return format!("\\sqrt{{{}}}", self.expr(b));
        }
        if let Node::Call(f, args) = self.a.node(b)
            && f.arity() == 1
            && *f != Func::Exp
        {
            return self.call_power(*f, args, Some(exp));
        }
        format!("{}^{{{exp}}}", self.wrap(b, ATOM))
    }
}

impl Style for Latex<'_> {
    fn arena(&self) -> &Arena {
        self.a
    }

    fn number(&self, v: f64) -> String {
        let s = fmt_num(v);
        match s.split_once('e') {
            Some((m, x)) => format!("{m} \\cdot 10^{{{x}}}"),
            None => s,
        }
    }

    fn symbol(&self, name: &str) -> String {
        latex_name(name)
    }

    fn paren(&self, s: &str) -> String {
        Self::paren(s)
    }

    fn power(&self, b: ExprId, x: ExprId, v: Option<f64>) -> String {
        match v {
            Some(v) => self.latex_power(b, &fmt_num(v), v),
            None => self.latex_power(b, &self.expr(x), f64::NAN),
        }
    }

    fn call(&self, f: Func, args: &[ExprId]) -> String {
        self.call_power(f, args, None)
    }

    fn product(&self, coeff: f64, factors: &[ExprId]) -> (String, u8) {
        let fr = fraction(self.a, coeff, factors);
        let join = |parts: &[String]| -> String {
            let mut s = String::new();
            for (i, p) in parts.iter().enumerate() {
                if i > 0 {
                    let digit = p.starts_with(|c: char| c.is_ascii_digit());
                    s.push_str(if digit { " \\cdot " } else { " " });
                }
                s.push_str(p);
            }
            s
        };
        let mut numer: Vec<String> = Vec::new();
        if fr.num_coeff != 1.0 || (fr.numer.is_empty() && fr.denom.is_empty()) {
            numer.push(fmt_num(fr.num_coeff));
        }
        let single = fr.numer.len() == 1 && numer.is_empty() && fr.denom.is_empty();
        // Each factor is printed once: printing it again to learn its precedence made the
        // time exponential in the nesting depth.
        let mut single_prec = PROD;
        for &f in &fr.numer {
            let (s, p) = self.show(f);
            single_prec = p;
            numer.push(if p < PROD && !single { Self::paren(&s) } else { s });
        }
        let mut denom: Vec<String> = Vec::new();
        if fr.den_coeff != 1.0 {
            denom.push(fmt_num(fr.den_coeff));
        }
        for &(b, v) in &fr.denom {
            denom.push(self.latex_power(b, &fmt_num(v), v));
        }
        let numer_s = if numer.is_empty() { "1".to_string() } else { join(&numer) };
        let (mut s, mut prec) = if denom.is_empty() {
            (numer_s, if single { single_prec } else { PROD })
        } else {
            (format!("\\frac{{{numer_s}}}{{{}}}", join(&denom)), ATOM)
        };
        if fr.negative {
            s = format!("-{}", if prec < PROD { Self::paren(&s) } else { s });
            prec = NEG;
        }
        (s, prec)
    }
}
