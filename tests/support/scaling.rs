//! Generated inputs of growing size, shared by tests/scaling.rs and benches/scaling.rs.
#![allow(dead_code)]

fn join(items: impl Iterator<Item = String>, sep: &str) -> String {
    items.collect::<Vec<_>>().join(sep)
}

/// n states driven by one control, `x_i' = u` (an 18-byte line per state).
pub fn integrators(n: usize) -> String {
    format!(
        "time t in [0, 1]\nstate {}\ncontrol u\n{}minimize integral(u^2)\n{}\nx0(1) = 1\n",
        join((0..n).map(|i| format!("x{i}")), ", "),
        join((0..n).map(|i| format!("x{i}' = u\n")), ""),
        join((0..n).map(|i| format!("x{i}(0) = 0")), ", "),
    )
}

/// A chain of n first-order lags driven at one end, with a quadratic cost.
pub fn chain(n: usize) -> String {
    format!(
        "time t in [0, 1]\nstate {}\ncontrol u\nx0' = u\n{}minimize integral(u^2 + {})\n{}\n",
        join((0..n).map(|i| format!("x{i}")), ", "),
        join((1..n).map(|i| format!("x{i}' = x{} - x{i}\n", i - 1)), ""),
        join((0..n).map(|i| format!("x{i}^2")), " + "),
        join((0..n).map(|i| format!("x{i}(0) = 1")), ", "),
    )
}

/// A running cost holding the product of n factors `sin(x + i)`.
pub fn product(n: usize) -> String {
    format!(
        "time t in [0, 1]\nstate x\ncontrol u\nx' = u\nminimize integral(u^2 + {})\nx(0) = 1\n",
        join((0..n).map(|i| format!("sin(x + {i})")), "*")
    )
}

/// `x^-x^-…^-x` with `levels` x's in the running cost.
pub fn tower(levels: usize) -> String {
    format!(
        "time t in [0, 1]\nstate x\ncontrol u\nx' = u\nminimize integral(u^2 + {})\nx(0) = 1\n",
        vec!["x"; levels].join("^-")
    )
}

/// `levels` named expressions, each using the one before twice.
pub fn lets(levels: usize) -> String {
    let mut s = String::from("time t in [0, 1]\nstate x, y\ncontrol u\nlet a0 = x + sin(y)\n");
    for i in 1..levels {
        s += &format!("let a{i} = a{}*cos(a{}) + 0.1*y\n", i - 1, i - 1);
    }
    s + &format!(
        "x' = y\ny' = u + 0.01*a{}\nminimize integral(u^2 + x^2)\nx(0) = 1, y(0) = 0\nx(1) = 0, y(1) = 0\n",
        levels - 1
    )
}

/// A running cost that is one flat sum of n terms.
pub fn long_sum(n: usize) -> String {
    format!(
        "time t in [0, 1]\nstate x\ncontrol u\nx' = u\nminimize integral(u^2 + {})\nx(0) = 1\n",
        join((0..n).map(|i| format!("{i}*x")), " + ")
    )
}

/// n squares on one line.
pub fn squares(n: usize) -> String {
    format!(
        "time t in [0, 1]\nstate x\ncontrol u\nx' = u\nminimize integral(u^2 + {})\nx(0) = 1\n",
        join((0..n).map(|i| format!("(x - {i})^2")), " + ")
    )
}

/// n copies of one error (an undeclared name).
pub fn repeated_errors(n: usize) -> String {
    format!(
        "time t in [0, 1]\nstate x\ncontrol u\nx' = u + {}\nminimize integral(u^2)\nx(0) = 1\n",
        vec!["y"; n].join(" + ")
    )
}

/// An undeclared name at the end of a line of about n bytes.
pub fn long_line(n: usize) -> String {
    format!(
        "time t in [0, 1]\nstate x\ncontrol u\nx' = u + {} + y\nminimize integral(u^2)\nx(0) = 1\n",
        vec!["x"; n / 4].join(" + ")
    )
}

/// A state and a dynamics line with two different names of n characters.
pub fn long_names(n: usize) -> String {
    let (a, b) = ("a".repeat(n), "b".repeat(n));
    format!("time t in [0, 1]\nstate {a}\ncontrol u\n{b}' = u\nminimize integral(u^2)\n")
}
