//! `cabletwin` (temporary entry point while the server lands).
use anyhow::Result;
use cabletwin::experiments::{self, ExperimentOptions};
use cabletwin_core::config::Config;
fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    anyhow::ensure!(
        args.first().map(|s| s.as_str()) == Some("experiment"),
        "usage: cabletwin experiment NAME [--json] [--out DIR] [--config F] [--controller C]"
    );
    let name = args.get(1).cloned().unwrap_or_default();
    let mut json = false;
    let mut out = None;
    let mut config = Config::default();
    let mut controller = None;
    let mut rest = Vec::new();
    let mut it = args[2..].iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--json" => json = true,
            "--out" => out = it.next().map(Into::into),
            "--controller" => controller = it.next().cloned(),
            "--config" => {
                config = Config::from_toml_str(&std::fs::read_to_string(it.next().unwrap())?)?
            }
            _ => rest.push(a.clone()),
        }
    }
    let r = experiments::run(
        &name,
        &ExperimentOptions {
            config,
            controller,
            out,
            args: rest,
        },
    )?;
    if json {
        println!("{}", serde_json::to_string_pretty(&r.json)?);
    } else {
        println!("{}", r.table);
    }
    Ok(())
}
