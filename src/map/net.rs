//! Serde mirror of the parts of SUMO's `.net.xml` and `.rou.xml` formats that the map uses.
//! Unknown elements and attributes are ignored.

use serde::Deserialize;

#[derive(Debug, Deserialize)]
pub struct NetFile {
    #[serde(rename = "edge", default)]
    pub edges: Vec<NetEdge>,
    #[serde(rename = "junction", default)]
    pub junctions: Vec<NetJunction>,
    #[serde(rename = "connection", default)]
    pub connections: Vec<NetConnection>,
}

#[derive(Debug, Deserialize)]
pub struct NetEdge {
    #[serde(rename = "@id")]
    pub id: String,
    #[serde(rename = "@function", default)]
    pub function: Option<String>,
    #[serde(rename = "@crossingEdges", default)]
    pub crossing_edges: Option<String>,
    #[serde(rename = "@priority", default)]
    pub priority: Option<i32>,
    #[serde(rename = "lane", default)]
    pub lanes: Vec<NetLane>,
}

#[derive(Debug, Deserialize)]
pub struct NetLane {
    #[serde(rename = "@id")]
    pub id: String,
    #[serde(rename = "@index")]
    pub index: u32,
    #[serde(rename = "@allow", default)]
    pub allow: Option<String>,
    #[serde(rename = "@disallow", default)]
    pub disallow: Option<String>,
    #[serde(rename = "@speed")]
    pub speed: f64,
    #[serde(rename = "@length")]
    pub length: f64,
    #[serde(rename = "@width", default)]
    pub width: Option<f64>,
    #[serde(rename = "@shape")]
    pub shape: String,
}

#[derive(Debug, Deserialize)]
pub struct NetJunction {
    #[serde(rename = "@id")]
    pub id: String,
    #[serde(rename = "@x")]
    pub x: f64,
    #[serde(rename = "@y")]
    pub y: f64,
    #[serde(rename = "@intLanes", default)]
    pub int_lanes: String,
    #[serde(rename = "@shape", default)]
    pub shape: String,
    #[serde(rename = "request", default)]
    pub requests: Vec<NetRequest>,
}

#[derive(Debug, Deserialize)]
pub struct NetRequest {
    #[serde(rename = "@index")]
    pub index: usize,
    #[serde(rename = "@response")]
    pub response: String,
    #[serde(rename = "@foes")]
    pub foes: String,
}

#[derive(Debug, Deserialize)]
pub struct NetConnection {
    #[serde(rename = "@from")]
    pub from: String,
    #[serde(rename = "@to")]
    pub to: String,
    #[serde(rename = "@fromLane")]
    pub from_lane: u32,
    #[serde(rename = "@toLane")]
    pub to_lane: u32,
    #[serde(rename = "@via", default)]
    pub via: Option<String>,
}

#[derive(Debug, Deserialize)]
pub struct RoutesFile {
    #[serde(rename = "vType", default)]
    pub vtypes: Vec<RouVType>,
    #[serde(rename = "route", default)]
    pub routes: Vec<RouRoute>,
}

#[derive(Debug, Deserialize)]
pub struct RouVType {
    #[serde(rename = "@id")]
    pub id: String,
    #[serde(rename = "@length", default)]
    pub length: Option<f64>,
    #[serde(rename = "@width", default)]
    pub width: Option<f64>,
}

#[derive(Debug, Deserialize)]
pub struct RouRoute {
    #[serde(rename = "@id")]
    pub id: String,
    #[serde(rename = "@edges")]
    pub edges: String,
}
