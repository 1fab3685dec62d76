use metapolicy_common::domains::car_sd::{CarSdConfig, SplitDynamics};
use metapolicy_common::domains::{Action, Domain};
use metapolicy_common::policies::file::PolicyFile;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let policy = PolicyFile::load(std::path::Path::new(&args[1]))
        .unwrap()
        .build()
        .unwrap();
    let dynamics = match args[2].as_str() {
        "d1" => SplitDynamics::D1,
        "d2" => SplitDynamics::D2,
        _ => SplitDynamics::Split,
    };
    let slip: f64 = args.get(4).map(|s| s.parse().unwrap()).unwrap_or(-0.03);
    let mut d = CarSdConfig {
        dynamics,
        slip: [0.0, slip],
        ..Default::default()
    }
    .build();
    let seed: u64 = args[3].parse().unwrap();
    d.reset(seed);
    let mut rng = metapolicy_common::seed::rng(1);
    let mut mem = vec![];
    loop {
        let a = policy.act(d.observation(), &mut mem, &mut rng);
        let out = d.step(&a).unwrap();
        let s = d.state();
        let Action::Discrete(ai) = a else { panic!() };
        println!(
            "{:3} a={} acc={:2} turn={:2} x={:6.3} y={:6.3} v={:6.3} th={:6.3} r={:.3} reg={}",
            d.elapsed(),
            ai,
            ai as i32 % 3 - 1,
            ai as i32 / 3 - 1,
            s[0],
            s[1],
            s[2],
            s[3],
            out.reward,
            d.region()
        );
        if out.done() {
            break;
        }
    }
}
