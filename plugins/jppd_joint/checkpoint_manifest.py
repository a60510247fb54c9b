"""sha256 of every checkpoint shipped in this repository, recorded in code.

A sidecar (``<file>.sha256``, ``<stem>.json``) can be replaced by anyone who can write the folder;
this table ships with the code. ``jppd_joint.checkpoint.verify_checkpoint`` requires a shipped
file (one under ``plugins/<package>/checkpoints/`` with its name here) to match its entry, whatever
its sidecar says. A new shipped checkpoint is added here in the commit that adds it
(``python -m jppd_joint.checkpoint_manifest`` prints the table for the files present).
"""

from __future__ import annotations

# "<package>/checkpoints/<file>" (relative to plugins/) -> sha256 hex digest
SHIPPED_SHA256: dict[str, str] = {
    "jppd_ethucy/checkpoints/diffusion_predictor@finetune__biwi_eth+biwi_hotel+crowds_zara03+uni_examples.pt":
        "a07fb91412af26f9e47f39352dc203784dabc3ae21afb9f6f6178a184fe15271",
    "jppd_ethucy/checkpoints/diffusion_predictor@finetune__biwi_eth+crowds_zara03+students001+students003+uni_examples.pt":
        "c3f27d1902dd6772d07830c56abd2024476e44a77a6f80813124b26e477bfc8e",
    "jppd_ethucy/checkpoints/diffusion_predictor@finetune__biwi_hotel+crowds_zara03+students001+students003+uni_examples.pt":
        "ae02b6165b2a9b99e82de2b203d41267720f3c2f128ce0569c9c54112372cf33",
    "jppd_ethucy/checkpoints/diffusion_predictor@mmd__biwi_eth+biwi_hotel+crowds_zara03+uni_examples.pt":
        "3f9858ce94d277c62c7f5059531b3fd7e0c1e0f063da11dc09e7b2abdb60cac8",
    "jppd_ethucy/checkpoints/diffusion_predictor@mmd__biwi_eth+crowds_zara03+students001+students003+uni_examples.pt":
        "4d316870a345cd86ae759da77ccbf43c7faea5cdb7941aca335f254bb5d4f506",
    "jppd_ethucy/checkpoints/diffusion_predictor@mmd__biwi_hotel+crowds_zara03+students001+students003+uni_examples.pt":
        "e25327b5e5a8230d04abbb5640e86e9046125642344b5ad95bc6456ce7dd5267",
    "jppd_ethucy/checkpoints/diffusion_predictor@zero_shot__synthetic.pt":
        "92354880ac32d94618eee9e4345bbe524ee050a06920b336baca95015611c799",
    "jppd_ethucy/checkpoints/diffusion_predictor__biwi_eth+biwi_hotel+crowds_zara03+uni_examples.pt":
        "f10811b3db7f1bc229780547649bdb33224cfdc9ecf01455aa9120f2c717c519",
    "jppd_ethucy/checkpoints/diffusion_predictor__biwi_eth+crowds_zara03+students001+students003+uni_examples.pt":
        "987b8c67d4516a448bd48a56fa13c57cb93b6abbc1218fc781557946c3eed722",
    "jppd_ethucy/checkpoints/diffusion_predictor__biwi_hotel+crowds_zara03+students001+students003+uni_examples.pt":
        "cb3c0aec1c169d82fc3a9ab33b6534e9214ee7198b361752d6d2eec789d6e498",
    "jppd_ethucy/checkpoints/jppd@finetune__biwi_eth+biwi_hotel+crowds_zara03+uni_examples.pt":
        "095bcad133a3dc90d0606a48e7198b4fa8bee833748a05222941a19cf7ccf24d",
    "jppd_ethucy/checkpoints/jppd@finetune__biwi_eth+crowds_zara03+students001+students003+uni_examples.pt":
        "1e421348561ee4320ecb46cd8b032c5296c656906dfaa1d3494543f7f7c3b34b",
    "jppd_ethucy/checkpoints/jppd@finetune__biwi_hotel+crowds_zara03+students001+students003+uni_examples.pt":
        "a3e93574569dfd01b8d3a6652c8b331f477d61e617f67c7ed42dea322375f2d1",
    "jppd_ethucy/checkpoints/jppd@mmd__biwi_eth+biwi_hotel+crowds_zara03+uni_examples.pt":
        "497419d0a33690ebce736a94cfd8c20eb3e2528ee809d9f7def2b6fa522a53af",
    "jppd_ethucy/checkpoints/jppd@mmd__biwi_eth+crowds_zara03+students001+students003+uni_examples.pt":
        "9af38e6c843cebebf18623af6e9c54d88a7f365220f318313ad8e03aeabfe5ce",
    "jppd_ethucy/checkpoints/jppd@mmd__biwi_hotel+crowds_zara03+students001+students003+uni_examples.pt":
        "bcc85cc575a2af18e6004ab09c4a45483b5c48ef40797baf6ec4f5ec1c2df0e8",
    "jppd_ethucy/checkpoints/jppd@zero_shot__synthetic.pt":
        "c3c7cf9bce8ad4b81c8ecf48ad98392f1cd18378edcd7131c6264c6081b380b2",
    "jppd_ethucy/checkpoints/jppd_native@finetune__biwi_eth+biwi_hotel+crowds_zara03+uni_examples.pt":
        "6065f665371a6b664cb0477d75a5b58913b9f9666eb9957632bd1382b032d3ed",
    "jppd_ethucy/checkpoints/jppd_native@mmd__biwi_eth+biwi_hotel+crowds_zara03+uni_examples.pt":
        "05a4efb31085fce7ca9af86f28c47dcc45034b8ab4215b1f71b6fbfc7b2bc127",
    "jppd_ethucy/checkpoints/social_lstm__biwi_eth+biwi_hotel+crowds_zara03+uni_examples.pt":
        "37c00d169683b0327214ab0f73405b3f8b07c99d123cd19b5b718dc8190f202b",
    "jppd_ethucy/checkpoints/social_lstm__biwi_eth+crowds_zara03+students001+students003+uni_examples.pt":
        "94af0a8e77cdc5618f7691023a1c844adb2ed7ec1d6abb2a439959cbd140a2de",
    "jppd_ethucy/checkpoints/social_lstm__biwi_hotel+crowds_zara03+students001+students003+uni_examples.pt":
        "f39c32936d5284b4a2d2b9b9a05d7177db9e1bab2d634a2ec686bf3b3534588e",
    "jppd_joint/checkpoints/blade_planner.pt":
        "7cb24bb839787a861339544c65c7926cb8450c7ebe99d00b8eded0e948845875",
    "jppd_joint/checkpoints/blade_predictor.pt":
        "a663e09ff7762fdf9f5c1ac9a977ed0fa5faf4b4c1e01f6069a4ed0d99a48380",
    "jppd_joint/checkpoints/jppd.pt":
        "13562a800312372886d7c4f3746fe58ec73f369e8b9b44fad77c9e28a3ce1c27",
    "jppd_joint/checkpoints/jppd_agent_short.pt":
        "e7c87448b4a0e5e9f2bcc08651ebebfcda8a0549c9d1c91b6ea51700d2c36592",
    "jppd_joint/checkpoints/jppd_agent_time.pt":
        "bbf340d2dc550374811bb0e5605335b1443f5590ae122ef877ab37cc6803273e",
    "jppd_joint/checkpoints/jppd_ddpm.pt":
        "72f9760e176580f0dabb465d35dbff81f4a6dae84cc7b1f724a955817215f6e5",
    "jppd_joint/checkpoints/jppd_uni.pt":
        "7643b9f081c016658cea1080851b958dcb596c8bf0b00e61cce1f7260a4aa151",
    "jppd_sarl/checkpoints/sarl_pilot.pt":  # a pilot (docs/sarl.md), not the evaluated SARL
        "dbf78938e5cde086dc58782c72f76dd0892351b843a9df697b5633c107ea92e7",
}


def _print_table() -> None:
    import hashlib
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    for p in sorted(root.glob("jppd_*/checkpoints/*.pt")):
        print(f'    "{p.relative_to(root).as_posix()}":\n        "{hashlib.sha256(p.read_bytes()).hexdigest()}",')


if __name__ == "__main__":
    _print_table()
