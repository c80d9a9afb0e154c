use controller::qp::problem_file;
use controller::qp::{ConstProblem, ConstSolver, Settings, Start};

fn t<const N: usize, const M: usize>(name: &str, settings: Settings, reps: usize) -> u32 {
    let dir = problem_file::shared_dir().unwrap();
    let f = problem_file::read(&dir.join(format!("{name}.json"))).unwrap();
    let qp = ConstProblem::<N, M, 0>::try_from_problem(&f.problem).unwrap();
    let mut s = Box::new(ConstSolver::<N, M, 0>::new(N, M, 0, settings).unwrap());
    let mut it = 0;
    for _ in 0..reps {
        it = s.solve(&qp, Start::Cold).iterations;
    }
    it
}

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let cap: u32 = a.get(2).map(|v| v.parse().unwrap()).unwrap_or(100);
    let reps: usize = a.get(3).map(|v| v.parse().unwrap()).unwrap_or(10000);
    let s = Settings { max_iter: cap, ..Settings::default() };
    let it = match a[1].as_str() {
        "lip" => t::<16, 32>("LIPMWALK0", s, reps),
        _ => t::<50, 100>("WHLIPBAL1", s, reps),
    };
    eprintln!("it {it}");
}
