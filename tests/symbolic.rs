//! The symbolic core through the calculator front door: simplification and derivative
//! tables, and properties checked on random expressions.

use ocp::model::lower_free;
use ocp::symbolic::{Arena, ExprId, eval};
use ocp::syntax::ast::{Expr, ExprKind};
use ocp::syntax::parse_expr;
use proptest::prelude::*;

fn simplify(src: &str) -> String {
    let mut a = Arena::new();
    let e = lower_free(src, &mut a).unwrap_or_else(|d| panic!("{src}: {}", d.message));
    a.text(e)
}

fn derive(var: &str, src: &str) -> String {
    let mut a = Arena::new();
    let e = lower_free(src, &mut a).unwrap_or_else(|d| panic!("{src}: {}", d.message));
    let s = a.symbol(var);
    let d = a.diff(e, s);
    a.text(d)
}

macro_rules! simplifies {
    ($($src:literal => $want:literal),* $(,)?) => {{ $( assert_eq!(simplify($src), $want, "simplify {}", $src); )* }};
}

macro_rules! derives {
    ($($var:ident: $src:literal => $want:literal),* $(,)?) => {{ $( assert_eq!(derive(stringify!($var), $src), $want, "d/d{} {}", stringify!($var), $src); )* }};
}

#[test]
#[rustfmt::skip]
fn simplification_table() {
    simplifies! {
        "x*1 + 0"           => "x",
        "x*x^2"             => "x^3",
        "x + x"             => "2*x",
        "2*x*y + 3*y*x"     => "5*x*y",
        "x - x"             => "0",
        "x/x"               => "1",
        "2*(a + b)"         => "2*a + 2*b",
        "(a*b)^2"           => "a^2*b^2",
        "(x^2)^3"           => "x^6",
        "sqrt(x)^2"         => "x",
        "sqrt(x^2)"         => "sqrt(x^2)",
        "-x^2"              => "-x^2",
        "a/(2*b)"           => "a/(2*b)",
        "x^-1"              => "1/x",
        "0.5*x"             => "x/2",
        "1 - x"             => "1 - x",
        "-x + 1"            => "1 - x",
        "sin(0) + cos(0)"   => "1",
        "sin(1)"            => "sin(1)",
        "sin(x)^2 + cos(x)^2" => "sin(x)^2 + cos(x)^2",
        "x*sign(x)"         => "abs(x)",
        "min(x, x)"         => "x",
        "2^10"              => "1024",
        "sqrt(4)"           => "2",
        "sqrt(2)"           => "sqrt(2)",
        "2.41*m"            => "2.41*m",
        "1e-7*x"            => "1e-7*x",
        "(x + y)/(x + y)"   => "1",
    }
}

#[test]
#[rustfmt::skip]
fn derivative_table() {
    derives! {
        x: "x^3"            => "3*x^2",
        x: "sin(x)^2"       => "2*sin(x)*cos(x)",
        x: "exp(2*x)"       => "2*exp(2*x)",
        x: "log(x)"         => "1/x",
        x: "sqrt(x)"        => "1/(2*sqrt(x))",
        x: "tan(x)"         => "1/cos(x)^2",
        x: "atan(x)"        => "1/(x^2 + 1)",
        x: "asin(x)"        => "1/sqrt(1 - x^2)",
        x: "acos(x)"        => "-1/sqrt(1 - x^2)",
        x: "sinh(x)"        => "cosh(x)",
        x: "cosh(x)"        => "sinh(x)",
        x: "tanh(x)"        => "1/cosh(x)^2",
        x: "abs(x)"         => "sign(x)",
        x: "sign(x)"        => "0",
        x: "x^y"            => "x^(y - 1)*y",
        y: "x^y"            => "x^y*log(x)",
        x: "atan2(y, x)"    => "-y/(y^2 + x^2)",
        y: "atan2(y, x)"    => "x/(y^2 + x^2)",
        x: "max(x, 0)"      => "sign(x)/2 + 0.5",
        x: "a*x^2/2 + b*x"  => "a*x + b",
    }
}

/// An evaluator on the syntax tree, independent of the symbolic core.
fn eval_ast(e: &Expr, env: &dyn Fn(&str) -> f64) -> f64 {
    match &e.kind {
        ExprKind::Num(v) => *v,
        ExprKind::Name(n) => env(n),
        ExprKind::Derivative(n, k) => env(&format!("{}{}", n.name, "'".repeat(*k))),
        ExprKind::Neg(x) => -eval_ast(x, env),
        ExprKind::Sum(ts) => {
            ts.iter().map(|(minus, t)| if *minus { -eval_ast(t, env) } else { eval_ast(t, env) }).sum()
        }
        ExprKind::Product(fs) => {
            fs.iter().map(|(div, f)| if *div { 1.0 / eval_ast(f, env) } else { eval_ast(f, env) }).product()
        }
        ExprKind::Pow(a, b) => eval_ast(a, env).powf(eval_ast(b, env)),
        ExprKind::Call(f, args) => {
            let v: Vec<f64> = args.iter().map(|a| eval_ast(a, env)).collect();
            match f.name.as_str() {
                "sin" => v[0].sin(),
                "cos" => v[0].cos(),
                "exp" => v[0].exp(),
                "log" => v[0].ln(),
                "sqrt" => v[0].sqrt(),
                "atan" => v[0].atan(),
                "tanh" => v[0].tanh(),
                other => panic!("unexpected function {other}"),
            }
        }
    }
}

fn expr_strategy() -> impl Strategy<Value = String> {
    let leaf = prop_oneof![
        Just("x".to_string()),
        Just("y".to_string()),
        Just("z".to_string()),
        (1..6i32).prop_map(|n| n.to_string()),
        Just("0.5".to_string()),
        Just("2.41".to_string()),
    ];
    leaf.prop_recursive(4, 40, 2, |inner| {
        prop_oneof![
            (inner.clone(), inner.clone()).prop_map(|(a, b)| format!("({a} + {b})")),
            (inner.clone(), inner.clone()).prop_map(|(a, b)| format!("({a} - {b})")),
            (inner.clone(), inner.clone()).prop_map(|(a, b)| format!("({a} * {b})")),
            (inner.clone(), inner.clone()).prop_map(|(a, b)| format!("({a} / (1 + ({b})^2))")),
            (inner.clone(), 1..4u32).prop_map(|(a, n)| format!("({a})^{n}")),
            inner.clone().prop_map(|a| format!("-({a})")),
            inner.clone().prop_map(|a| format!("sin({a})")),
            inner.clone().prop_map(|a| format!("cos({a})")),
            inner.clone().prop_map(|a| format!("exp(sin({a}))")),
            inner.clone().prop_map(|a| format!("sqrt(1 + ({a})^2)")),
            inner.clone().prop_map(|a| format!("log(2 + sin({a}))")),
            inner.clone().prop_map(|a| format!("atan({a})")),
            inner.prop_map(|a| format!("tanh({a})")),
        ]
    })
}

fn value(a: &Arena, e: ExprId, pt: (f64, f64, f64)) -> f64 {
    let (x, y, z) = (a.lookup_symbol("x"), a.lookup_symbol("y"), a.lookup_symbol("z"));
    eval(a, e, &|s| {
        Some(if Some(s) == x {
            pt.0
        } else if Some(s) == y {
            pt.1
        } else if Some(s) == z {
            pt.2
        } else {
            f64::NAN
        })
    })
    .unwrap_or(f64::NAN)
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + a.abs().max(b.abs()))
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]

    /// Canonical simplification never changes an expression's value.
    #[test]
    fn simplification_preserves_value(src in expr_strategy(), x in -2.0..2.0f64, y in -2.0..2.0f64, z in -2.0..2.0f64) {
        let ast = parse_expr(&src).unwrap();
        let env = |n: &str| match n { "x" => x, "y" => y, _ => z };
        let direct = eval_ast(&ast, &env);
        let mut a = Arena::new();
        for n in ["x", "y", "z"] { a.symbol(n); }
        let e = lower_free(&src, &mut a).unwrap();
        let simplified = value(&a, e, (x, y, z));
        prop_assume!(direct.is_finite() && direct.abs() < 1e8);
        prop_assert!(close(direct, simplified, 1e-9), "{src}: {direct} vs {simplified} ({})", a.text(e));
    }

    /// Exact derivatives agree with central finite differences.
    #[test]
    fn derivatives_match_finite_differences(src in expr_strategy(), x in -2.0..2.0f64, y in -2.0..2.0f64, z in -2.0..2.0f64) {
        let mut a = Arena::new();
        for n in ["x", "y", "z"] { a.symbol(n); }
        let e = lower_free(&src, &mut a).unwrap();
        let xs = a.symbol("x");
        let d = a.diff(e, xs);
        let exact = value(&a, d, (x, y, z));
        let fd = |h: f64| (value(&a, e, (x + h, y, z)) - value(&a, e, (x - h, y, z))) / (2.0 * h);
        let (f1, f2) = (fd(1e-5), fd(2e-5));
        // Skip points where the difference quotient itself is not converged.
        prop_assume!(f1.is_finite() && exact.is_finite() && close(f1, f2, 1e-6));
        prop_assert!(close(exact, f1, 1e-5), "d/dx {src} = {}: {exact} vs {f1}", a.text(d));
    }

    /// Printed expressions read back to the same expression.
    #[test]
    fn printing_round_trips(src in expr_strategy()) {
        let mut a = Arena::new();
        for n in ["x", "y", "z"] { a.symbol(n); }
        let e = lower_free(&src, &mut a).unwrap();
        let printed = a.text(e);
        let back = lower_free(&printed, &mut a).unwrap();
        prop_assert_eq!(a.text(back), printed.clone(), "from {}", src);
        for pt in [(0.3, -0.7, 1.1), (-1.3, 0.4, 0.2)] {
            let (v1, v2) = (value(&a, e, pt), value(&a, back, pt));
            prop_assume!(v1.is_finite());
            prop_assert!(close(v1, v2, 1e-12), "{printed}: {v1} vs {v2}");
        }
    }
}

#[test]
fn latex_of_a_derivation_reads_like_the_textbook() {
    let mut a = Arena::new();
    let e = lower_free("-p_x2^2/(2*b) + alpha*tf", &mut a).unwrap();
    assert_eq!(a.latex(e), "\\alpha t_{f} - \\frac{p_{x_{2}}^{2}}{2 b}");
}
