use super::*;

fn setup() -> (Arena, ExprId, ExprId, ExprId) {
    let mut a = Arena::new();
    let x = a.named("x");
    let y = a.named("y");
    let b = a.named("b");
    (a, x, y, b)
}

#[test]
fn interning_shares_equal_expressions() {
    let (mut a, x, y, _) = setup();
    let e1 = a.add(&[x, y]);
    let e2 = a.add(&[y, x]);
    assert_eq!(e1, e2);
}

#[test]
fn collects_like_terms_and_powers() {
    let (mut a, x, y, _) = setup();
    let x2 = a.powi(x, 2);
    let p = a.mul(&[x, x2]);
    assert_eq!(a.text(p), "x^3");
    let two = a.num(2.0);
    let t = a.mul(&[two, x, y]);
    let s = a.add(&[t, x, t]);
    assert_eq!(a.text(s), "x + 4*x*y");
    let d = a.sub(x, x);
    assert_eq!(a.text(d), "0");
}

#[test]
fn prints_fractions_and_signs() {
    let (mut a, x, y, b) = setup();
    let q = a.div(y, b);
    let u = a.neg(q);
    assert_eq!(a.text(u), "-y/b");
    let y2 = a.powi(y, 2);
    let two = a.num(2.0);
    let den = a.mul(&[two, b]);
    let f = a.div(y2, den);
    let g = a.neg(f);
    let e = a.add(&[g, x]);
    assert_eq!(a.text(e), "x - y^2/(2*b)");
    let s = a.sqrt(x);
    assert_eq!(a.text(s), "sqrt(x)");
    let r = a.powi(s, 2);
    assert_eq!(a.text(r), "x");
    let sum = a.add(&[x, y]);
    let inv = a.powi(sum, -1);
    let p = a.mul(&[x, inv]);
    assert_eq!(a.text(p), "x/(x + y)");
}

#[test]
fn differentiates_products_and_chains() {
    let (mut a, x, _, _) = setup();
    let xs = a.as_sym(x).unwrap();
    let s = a.call1(Func::Sin, x);
    let s2 = a.powi(s, 2);
    let d = a.diff(s2, xs);
    assert_eq!(a.text(d), "2*sin(x)*cos(x)");
    let l = a.call1(Func::Log, x);
    let d = a.diff(l, xs);
    assert_eq!(a.text(d), "1/x");
}

#[test]
fn numbers_fold_exactly_only() {
    let mut a = Arena::new();
    let one = a.one();
    let s = a.call1(Func::Sin, one);
    assert_eq!(a.text(s), "sin(1)");
    let z = a.zero();
    let c = a.call1(Func::Cos, z);
    assert_eq!(a.text(c), "1");
    let two = a.num(2.0);
    let r = a.sqrt(two);
    assert_eq!(a.text(r), "sqrt(2)");
}

#[test]
fn latex_names() {
    use print::latex_name;
    assert_eq!(latex_name("theta"), "\\theta");
    assert_eq!(latex_name("x1"), "x_{1}");
    assert_eq!(latex_name("p_x1"), "p_{x_{1}}");
    assert_eq!(latex_name("thetadot"), "\\dot{\\theta}");
    assert_eq!(latex_name("x1(tf)"), "x_{1}(t_{f})");
    assert_eq!(latex_name("θ"), "\\theta");
}

#[test]
fn wrap_maps_angles_into_minus_pi_to_pi() {
    use std::f64::consts::PI;
    let w = |a: f64| apply(Func::Wrap, &[a]);
    assert!((w(1.5 * PI) + 0.5 * PI).abs() < 1e-15);
    assert_eq!(w(PI), PI);
    assert!((w(-PI) - PI).abs() < 1e-15);
    assert!((w(7.0) - (7.0 - 2.0 * PI)).abs() < 1e-15);
    assert_eq!(w(0.25), 0.25);
}

#[test]
fn sinc_and_its_derivative_keep_their_digits_near_zero() {
    for x in [0.0, 1e-9, 1e-5, 1e-3, 0.009, 0.011, 0.099, 0.101, 0.5] {
        let s = apply(Func::Sinc, &[x]);
        let exact = if x == 0.0 { 1.0 } else { x.sin() / x };
        assert!((s - exact).abs() <= 1e-15, "sinc({x})");
        // Against the Taylor series to x¹¹ (exact to roundoff for |x| ≤ 0.5 at this order).
        let d = apply(Func::DSinc, &[x]);
        let series: f64 = (1..=12)
            .map(|k| {
                let fact: f64 = (1..=2 * k + 1).map(f64::from).product();
                (-1f64).powi(k) * f64::from(2 * k) * x.powi(2 * k - 1) / fact
            })
            .sum();
        assert!((d - series).abs() <= 1e-13 * series.abs() + 1e-300, "dsinc({x}) = {d}, {series}");
    }
}
