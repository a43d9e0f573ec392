//! `universal6d-models fetch` downloads, verifies and prepares the DINOv2
//! model and the ONNX Runtime library into the cache
//! (`$UNIVERSAL6D_HOME`, default `~/.cache/universal6d`);
//! `universal6d-models inspect MODEL.onnx` lists a model's inputs, outputs
//! and candidate feature tensors.

use std::process::ExitCode;

use universal6d_features2d::models::{cache_dir, fetch};
use universal6d_features2d::onnx_prep::summarize;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.first().map(String::as_str) {
        Some("fetch") => {
            let dir = args.get(1).map_or_else(cache_dir, std::path::PathBuf::from);
            match fetch(&dir, &mut |line| println!("{line}")) {
                Ok(p) => {
                    println!("runtime  {}", p.runtime.display());
                    println!("model    {}", p.prepared.display());
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("error: {e}");
                    ExitCode::from(2)
                }
            }
        }
        Some("inspect") => {
            let Some(path) = args.get(1) else {
                eprintln!("usage: universal6d-models inspect MODEL.onnx");
                return ExitCode::from(2);
            };
            match std::fs::read(path)
                .map_err(|e| e.to_string())
                .and_then(|b| summarize(&b).map_err(|e| e.to_string()))
            {
                Ok(s) => {
                    println!(
                        "inputs:  {:?}\noutputs: {:?}\nnodes:   {}",
                        s.inputs, s.outputs, s.nodes
                    );
                    for t in s
                        .produced
                        .iter()
                        .filter(|t| t.contains("layer.") && t.ends_with("Add_1_output_0"))
                    {
                        println!("block output: {t}");
                    }
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("error: {path}: {e}");
                    ExitCode::from(2)
                }
            }
        }
        _ => {
            eprintln!("usage: universal6d-models fetch [DIR] | inspect MODEL.onnx");
            ExitCode::from(2)
        }
    }
}
