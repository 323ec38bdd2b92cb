//! Hock–Schittkowski test problems (Hock & Schittkowski, *Test Examples for Nonlinear
//! Programming Codes*, LNEMS 187, 1981): statements, standard starts, published optima.

use super::symbolic_nlp::{Row, SymbolicNlp};

const INF: f64 = f64::INFINITY;

pub struct Hs {
    pub name: &'static str,
    pub vars: Vec<(&'static str, f64, f64)>,
    pub objective: &'static str,
    pub rows: Vec<Row<'static>>,
    pub x0: Vec<f64>,
    pub x_star: Vec<f64>,
    pub f_star: f64,
}

fn free(names: &[&'static str]) -> Vec<(&'static str, f64, f64)> {
    names.iter().map(|&n| (n, -INF, INF)).collect()
}

pub fn hock_schittkowski() -> Vec<Hs> {
    let s7 = 7f64.sqrt();
    vec![
        Hs {
            name: "hs1",
            vars: vec![("x1", -INF, INF), ("x2", -1.5, INF)],
            objective: "100*(x2 - x1^2)^2 + (1 - x1)^2",
            rows: vec![],
            x0: vec![-2.0, 1.0],
            x_star: vec![1.0, 1.0],
            f_star: 0.0,
        },
        Hs {
            name: "hs6",
            vars: free(&["x1", "x2"]),
            objective: "(1 - x1)^2",
            rows: vec![Row(0.0, "10*(x2 - x1^2)", 0.0)],
            x0: vec![-1.2, 1.0],
            x_star: vec![1.0, 1.0],
            f_star: 0.0,
        },
        Hs {
            name: "hs7",
            vars: free(&["x1", "x2"]),
            objective: "log(1 + x1^2) - x2",
            rows: vec![Row(4.0, "(1 + x1^2)^2 + x2^2", 4.0)],
            x0: vec![2.0, 2.0],
            x_star: vec![0.0, 3f64.sqrt()],
            f_star: -(3f64.sqrt()),
        },
        Hs {
            name: "hs11",
            vars: free(&["x1", "x2"]),
            objective: "(x1 - 5)^2 + x2^2 - 25",
            rows: vec![Row(0.0, "x2 - x1^2", INF)],
            x0: vec![4.9, 0.1],
            x_star: vec![1.234772825, 1.524663929],
            f_star: -8.498464223,
        },
        Hs {
            name: "hs12",
            vars: free(&["x1", "x2"]),
            objective: "x1^2/2 + x2^2 - x1*x2 - 7*x1 - 7*x2",
            rows: vec![Row(0.0, "25 - 4*x1^2 - x2^2", INF)],
            x0: vec![0.0, 0.0],
            x_star: vec![2.0, 3.0],
            f_star: -30.0,
        },
        Hs {
            name: "hs14",
            vars: free(&["x1", "x2"]),
            objective: "(x1 - 2)^2 + (x2 - 1)^2",
            rows: vec![Row(0.0, "x1 - 2*x2 + 1", 0.0), Row(0.0, "1 - x1^2/4 - x2^2", INF)],
            x0: vec![2.0, 2.0],
            x_star: vec![(s7 - 1.0) / 2.0, (s7 + 1.0) / 4.0],
            f_star: 9.0 - 23.0 * s7 / 8.0,
        },
        Hs {
            name: "hs15",
            vars: vec![("x1", -INF, 0.5), ("x2", -INF, INF)],
            objective: "100*(x2 - x1^2)^2 + (1 - x1)^2",
            rows: vec![Row(1.0, "x1*x2", INF), Row(0.0, "x1 + x2^2", INF)],
            x0: vec![-2.0, 1.0],
            x_star: vec![0.5, 2.0],
            f_star: 306.5,
        },
        Hs {
            name: "hs21",
            vars: vec![("x1", 2.0, 50.0), ("x2", -50.0, 50.0)],
            objective: "x1^2/100 + x2^2 - 100",
            rows: vec![Row(10.0, "10*x1 - x2", INF)],
            x0: vec![-1.0, -1.0],
            x_star: vec![2.0, 0.0],
            f_star: -99.96,
        },
        Hs {
            name: "hs28",
            vars: free(&["x1", "x2", "x3"]),
            objective: "(x1 + x2)^2 + (x2 + x3)^2",
            rows: vec![Row(1.0, "x1 + 2*x2 + 3*x3", 1.0)],
            x0: vec![-4.0, 1.0, 1.0],
            x_star: vec![0.5, -0.5, 0.5],
            f_star: 0.0,
        },
        Hs {
            name: "hs35",
            vars: vec![("x1", 0.0, INF), ("x2", 0.0, INF), ("x3", 0.0, INF)],
            objective: "9 - 8*x1 - 6*x2 - 4*x3 + 2*x1^2 + 2*x2^2 + x3^2 + 2*x1*x2 + 2*x1*x3",
            rows: vec![Row(-INF, "x1 + x2 + 2*x3", 3.0)],
            x0: vec![0.5, 0.5, 0.5],
            x_star: vec![4.0 / 3.0, 7.0 / 9.0, 4.0 / 9.0],
            f_star: 1.0 / 9.0,
        },
        Hs {
            name: "hs39",
            vars: free(&["x1", "x2", "x3", "x4"]),
            objective: "-x1",
            rows: vec![Row(0.0, "x2 - x1^3 - x3^2", 0.0), Row(0.0, "x1^2 - x2 - x4^2", 0.0)],
            x0: vec![2.0; 4],
            x_star: vec![1.0, 1.0, 0.0, 0.0],
            f_star: -1.0,
        },
        Hs {
            name: "hs43",
            vars: free(&["x1", "x2", "x3", "x4"]),
            objective: "x1^2 + x2^2 + 2*x3^2 + x4^2 - 5*x1 - 5*x2 - 21*x3 + 7*x4",
            rows: vec![
                Row(0.0, "8 - x1^2 - x2^2 - x3^2 - x4^2 - x1 + x2 - x3 + x4", INF),
                Row(0.0, "10 - x1^2 - 2*x2^2 - x3^2 - 2*x4^2 + x1 + x4", INF),
                Row(0.0, "5 - 2*x1^2 - x2^2 - x3^2 - 2*x1 + x2 + x4", INF),
            ],
            x0: vec![0.0; 4],
            x_star: vec![0.0, 1.0, 2.0, -1.0],
            f_star: -44.0,
        },
        Hs {
            name: "hs48",
            vars: free(&["x1", "x2", "x3", "x4", "x5"]),
            objective: "(x1 - 1)^2 + (x2 - x3)^2 + (x4 - x5)^2",
            rows: vec![Row(5.0, "x1 + x2 + x3 + x4 + x5", 5.0), Row(-3.0, "x3 - 2*(x4 + x5)", -3.0)],
            x0: vec![3.0, 5.0, -3.0, 2.0, -2.0],
            x_star: vec![1.0; 5],
            f_star: 0.0,
        },
        Hs {
            name: "hs71",
            vars: vec![("x1", 1.0, 5.0), ("x2", 1.0, 5.0), ("x3", 1.0, 5.0), ("x4", 1.0, 5.0)],
            objective: "x1*x4*(x1 + x2 + x3) + x3",
            rows: vec![Row(25.0, "x1*x2*x3*x4", INF), Row(40.0, "x1^2 + x2^2 + x3^2 + x4^2", 40.0)],
            x0: vec![1.0, 5.0, 5.0, 1.0],
            x_star: vec![1.0, 4.7429994, 3.8211503, 1.3794082],
            f_star: 17.0140173,
        },
        Hs {
            name: "hs100",
            vars: free(&["x1", "x2", "x3", "x4", "x5", "x6", "x7"]),
            objective: "(x1 - 10)^2 + 5*(x2 - 12)^2 + x3^4 + 3*(x4 - 11)^2 + 10*x5^6 + 7*x6^2 + x7^4 - 4*x6*x7 - 10*x6 - 8*x7",
            rows: vec![
                Row(0.0, "127 - 2*x1^2 - 3*x2^4 - x3 - 4*x4^2 - 5*x5", INF),
                Row(0.0, "282 - 7*x1 - 3*x2 - 10*x3^2 - x4 + x5", INF),
                Row(0.0, "196 - 23*x1 - x2^2 - 6*x6^2 + 8*x7", INF),
                Row(0.0, "-4*x1^2 - x2^2 + 3*x1*x2 - 2*x3^2 - 5*x6 + 11*x7", INF),
            ],
            x0: vec![1.0, 2.0, 0.0, 4.0, 0.0, 1.0, 1.0],
            x_star: vec![2.330499, 1.951372, -0.4775414, 4.365726, -0.624487, 1.038131, 1.594227],
            f_star: 680.6300573,
        },
    ]
}

impl Hs {
    pub fn problem(&self) -> SymbolicNlp {
        SymbolicNlp::new(&self.vars, self.objective, &self.rows)
    }
}
